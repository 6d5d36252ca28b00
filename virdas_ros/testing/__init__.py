"""Test support: isolated rclpy contexts and spinning until a condition holds."""
