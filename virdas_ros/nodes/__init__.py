"""rclpy nodes of the VIRDAS-ROS graph, one node per module."""
