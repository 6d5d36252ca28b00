"""Glue shared by the rclpy nodes and commands: message conversion, QoS, node entry points."""
