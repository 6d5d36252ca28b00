"""VIRDAS-ROS: physics-based virtual assembly as a ROS 2 Jazzy node graph."""

__version__ = "0.1.0"
