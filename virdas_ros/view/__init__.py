"""The live browser view of a session (viser) and its Foxglove live server; rclpy-free helpers."""
