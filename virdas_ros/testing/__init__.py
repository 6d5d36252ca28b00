"""Test support: isolated rclpy contexts and spinning until a condition holds, browser and viser clients,
and the oracles the tests compare with (``projection_oracle``, ``point_mass``: pure, no rclpy)."""
