"""Pure numpy core of VIRDAS-ROS: nothing under this package imports rclpy."""
