"""Turn trajectories and glove samples (files or synthetic) into tracker/glove recordings, timestamps kept."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.grasp import GraspDetector, load_glove_csv
from virdas_ros.core.trajectory import FrameConversion, Trajectory, load_trajectory
from virdas_ros.bag.writer import BagWriter

HAND_POSE_TOPIC = "/hand/pose"
GLOVE_JOINT_STATES_TOPIC = "/glove/joint_states"
GLOVE_GRASP_TOPIC = "/glove/grasp"


def _stamp(time_ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=time_ns // 1_000_000_000, nanosec=time_ns % 1_000_000_000)


def times_to_ns(times_s: np.ndarray, times_ns: np.ndarray | None, time_offset_s: float) -> list[int]:
    """Sample times as integer ns since the epoch: the exact parsed ones when known, plus the offset."""
    offset_ns = int(round(time_offset_s * 1e9))
    base = times_ns.tolist() if times_ns is not None else [int(round(float(t) * 1e9)) for t in times_s]
    result = [int(t) + offset_ns for t in base]
    if result and min(result) < 0:
        raise InputError(f"time {min(result) * 1e-9} s is before the epoch; use a time offset to shift it")
    return result


def pose_messages(trajectory: Trajectory, frame_id: str = "world", time_offset_s: float = 0.0) -> Iterator[tuple[int, object]]:
    """(time [ns], PoseStamped) per trajectory sample; header stamp = sample time + offset."""
    from geometry_msgs.msg import PoseStamped

    times_ns = times_to_ns(trajectory.times_s, trajectory.times_ns, time_offset_s)
    for time_ns, position_m, quaternion in zip(times_ns, trajectory.positions_m, trajectory.quaternions_xyzw):
        message = PoseStamped()
        message.header.stamp = _stamp(time_ns)
        message.header.frame_id = frame_id
        message.pose.position.x, message.pose.position.y, message.pose.position.z = (float(v) for v in position_m)
        (message.pose.orientation.x, message.pose.orientation.y,
         message.pose.orientation.z, message.pose.orientation.w) = (float(v) for v in quaternion)
        yield time_ns, message


def glove_messages(times_s: np.ndarray, joint_names: tuple[str, ...], positions_rad: np.ndarray,
                   detector: GraspDetector, frame_id: str = "glove", time_offset_s: float = 0.0,
                   times_ns: np.ndarray | None = None) -> Iterator[tuple[int, object, object]]:
    """(time [ns], JointState, GraspState) per glove sample, the grasp decided with hysteresis."""
    from sensor_msgs.msg import JointState

    from virdas_msgs.msg import GraspState

    for time_ns, positions in zip(times_to_ns(times_s, times_ns, time_offset_s), positions_rad):
        joints = JointState()
        joints.header.stamp = _stamp(time_ns)
        joints.header.frame_id = frame_id
        joints.name = list(joint_names)
        joints.position = [float(v) for v in positions]
        flexion_rad = detector.flexion_rad(joint_names, positions)
        grasp = GraspState(header=joints.header, grasping=detector.update(flexion_rad), flexion_rad=flexion_rad,
                           close_threshold_rad=detector.close_threshold_rad,
                           open_threshold_rad=detector.open_threshold_rad)
        yield time_ns, joints, grasp


def write_session(output: str | Path, trajectory: Trajectory | None, glove: tuple | None = None, *,
                  frame_id: str = "world", time_offset_s: float = 0.0, detector: GraspDetector | None = None,
                  hand_topic: str = HAND_POSE_TOPIC, overwrite: bool = False) -> int:
    """Write hand poses and optionally glove samples ``(times_s, joint_names, positions_rad[, times_ns])``
    as the drivers would have published them (their QoS in the metadata); returns the message count."""
    from rclpy.serialization import serialize_message

    from virdas_ros.bag.qos import dump_offered_qos
    from virdas_ros.ros.topics import STREAM_QOS

    qos_yaml = dump_offered_qos([STREAM_QOS])
    entries: list[tuple[int, int, bytes]] = []
    with BagWriter(output, overwrite=overwrite, flush_period_s=1e9) as writer:
        if trajectory is not None:
            pose_channel = writer.add_topic(hand_topic, "geometry_msgs/msg/PoseStamped", qos_yaml)
            entries += [(t, pose_channel, serialize_message(m))
                        for t, m in pose_messages(trajectory, frame_id, time_offset_s)]
        if glove is not None:
            joint_channel = writer.add_topic(GLOVE_JOINT_STATES_TOPIC, "sensor_msgs/msg/JointState", qos_yaml)
            grasp_channel = writer.add_topic(GLOVE_GRASP_TOPIC, "virdas_msgs/msg/GraspState", qos_yaml)
            times_s, joint_names, positions_rad, *exact = glove
            for t, joints, grasp in glove_messages(times_s, joint_names, positions_rad, detector or GraspDetector(),
                                                   time_offset_s=time_offset_s, times_ns=exact[0] if exact else None):
                entries.append((t, joint_channel, serialize_message(joints)))
                entries.append((t, grasp_channel, serialize_message(grasp)))
        entries.sort(key=lambda entry: (entry[0], entry[1]))
        for time_ns, channel, data in entries:
            writer.write(channel, time_ns, data)
        return writer.message_count


def import_recording(input_path: str | Path, output_path: str | Path, *, topic: str = HAND_POSE_TOPIC,
                     frame_id: str = "world", position_unit: str = "m", axis_convention: str = "z_up",
                     time_offset_s: float = 0.0, glove_path: str | Path | None = None, glove_unit: str = "rad",
                     overwrite: bool = False) -> int:
    """``virdas bag import``: a TUM/CSV trajectory (converted to metres, z up) and an optional glove CSV."""
    trajectory = load_trajectory(input_path)
    conversion = FrameConversion.from_names(position_unit=position_unit, axis_convention=axis_convention)
    positions_m, quaternions = conversion.apply(trajectory.positions_m, trajectory.quaternions_xyzw)
    trajectory = Trajectory(trajectory.times_s, positions_m, quaternions, trajectory.times_ns)
    glove = None
    if glove_path is not None:
        recording = load_glove_csv(glove_path, unit=glove_unit)
        glove = (recording.times_s, recording.joint_names, recording.positions_rad, recording.times_ns)
    return write_session(output_path, trajectory, glove, frame_id=frame_id, time_offset_s=time_offset_s,
                         hand_topic=topic, overwrite=overwrite)
