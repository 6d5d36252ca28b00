"""Fixtures of the bag tests: sample messages and a small two-topic recording written with BagWriter."""

from __future__ import annotations

from pathlib import Path

import pytest

from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message

from virdas_msgs.msg import GraspState
from virdas_ros.bag.qos import dump_offered_qos
from virdas_ros.bag.writer import BagWriter
from virdas_ros.ros.topics import STREAM_QOS

START_NS = 1_735_689_600_000_000_000  # 2025-01-01T00:00:00Z


def sample_pose(i: int) -> PoseStamped:
    message = PoseStamped()
    message.header.frame_id = "world"
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(START_NS + i * 10_000_000, 1_000_000_000)
    message.pose.position.x = 0.001 * i
    message.pose.position.z = 0.10 - 0.0005 * i
    return message


def sample_grasp(i: int) -> GraspState:
    return GraspState(grasping=(i % 50) > 25, flexion_rad=0.01 * i, close_threshold_rad=1.0, open_threshold_rad=0.6)


def write_sample_bag(path: Path, count: int = 200, **writer_options) -> tuple[list, list]:
    """``count`` poses at 100 Hz and ``count`` grasps interleaved; returns the two message lists."""
    poses = [sample_pose(i) for i in range(count)]
    grasps = [sample_grasp(i) for i in range(count)]
    qos_yaml = dump_offered_qos([STREAM_QOS])
    with BagWriter(path, **writer_options) as writer:
        pose_channel = writer.add_topic("/hand/pose", "geometry_msgs/msg/PoseStamped", qos_yaml)
        grasp_channel = writer.add_topic("/glove/grasp", "virdas_msgs/msg/GraspState", qos_yaml)
        for i in range(count):
            writer.write(pose_channel, START_NS + i * 10_000_000, serialize_message(poses[i]))
            writer.write(grasp_channel, START_NS + i * 10_000_000 + 5_000_000, serialize_message(grasps[i]))
    return poses, grasps


@pytest.fixture
def sample_bag(tmp_path):
    """(path, poses, grasps) of a complete 400-message recording."""
    path = tmp_path / "session.mcap"
    poses, grasps = write_sample_bag(path)
    return path, poses, grasps


@pytest.fixture
def bag_writer():
    """The function that writes the sample recording, for tests that need writer options."""
    return write_sample_bag
