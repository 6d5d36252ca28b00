"""Shared pytest fixtures: each ROS test gets its own Context on its own domain; nothing is left behind."""

import os

import pytest

from virdas_ros.ros.dds_profile import use_graph_dds_profile
from virdas_ros.testing.leftovers import fastdds_shm_files, kill_children, remove_dead_fastdds_shm

# Keep discovery on this host: tests never talk to another machine's graph. The graph's profile
# (UDP on loopback, no shared memory) is chosen here, before any participant, for this process
# and every process a test starts with its environment.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
use_graph_dds_profile()

LEFT_BEHIND: dict[str, list[str]] = {"shared-memory files": [], "processes": []}


@pytest.fixture(scope="session", autouse=True)
def no_shared_memory_left_behind():
    """Fast DDS segments made during the run by processes that died without removing them are removed."""
    baseline = fastdds_shm_files()
    yield
    # Every process of the run has ended; 1 s spares a segment another user's process is making.
    LEFT_BEHIND["shared-memory files"] += remove_dead_fastdds_shm(baseline, fresh_s=1.0)


@pytest.fixture(autouse=True)
def no_process_left_behind():
    """A node a failing test started must not go on publishing on a domain the next test may reserve."""
    yield
    LEFT_BEHIND["processes"] += kill_children()


def pytest_terminal_summary(terminalreporter):
    for what, found in LEFT_BEHIND.items():
        if found:
            terminalreporter.write_line(f"left behind and removed, {what}: {len(found)}: {', '.join(found[:10])}")


@pytest.fixture
def ros_graph():
    """A RosTestGraph: fresh rclpy Context on a reserved ROS domain, executor, teardown."""
    from virdas_ros.testing.ros_harness import ros_graph as make_graph

    with make_graph() as graph:
        yield graph
