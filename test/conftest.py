"""Shared pytest fixtures: each ROS test gets its own Context on its own domain."""

import os

import pytest

# Keep discovery on this host: tests never talk to another machine's graph.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.fixture
def ros_graph():
    """A RosTestGraph: fresh rclpy Context on a reserved ROS domain, executor, teardown."""
    from virdas_ros.testing.ros_harness import ros_graph as make_graph

    with make_graph() as graph:
        yield graph
