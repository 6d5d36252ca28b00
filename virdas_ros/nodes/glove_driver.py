"""Glove driver node: publishes finger JointState [rad] and GraspState (flexion with hysteresis) from a relay,
a file or a script."""

from __future__ import annotations

import sys

import numpy as np
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from virdas_msgs.msg import GraspState
from virdas_ros.core.errors import InputError
from virdas_ros.core.grasp import (
    DEFAULT_JOINT_NAMES,
    JOINT_UNITS,
    GloveRecording,
    GraspDetector,
    SyntheticGlove,
    joint_positions_to_rad,
    load_glove_csv,
)
from virdas_ros.core.trajectory import motion_time_s, recorded_time_s
from virdas_ros.ros.conversions import seconds_to_time
from virdas_ros.ros.parameters import declare_choice, declare_driver_settings, declare_input_file, declare_number
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.topics import GLOVE_GRASP, GLOVE_JOINT_STATES, RELAY_QOS, STREAM_QOS
from virdas_ros.ros.log_gate import log_due


class GloveDriver(Node):
    """Publishes ``/glove/joint_states`` and ``/glove/grasp``; see docs/bags-and-drivers.md."""

    def __init__(self, *, context=None, node_name: str = "glove_driver", **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        try:
            self.source, self.frame_id, self.rate_hz, self.stamp_source, self.loop = \
                declare_driver_settings(self, "glove")
            self.input_unit = declare_choice(self, "input_unit", "rad", tuple(JOINT_UNITS))
            flexion_joints = self.declare_parameter("flexion_joints", Parameter.Type.STRING_ARRAY).value or ()
            self.detector = GraspDetector(
                close_threshold_rad=declare_number(self, "close_threshold_rad", 1.0),
                open_threshold_rad=declare_number(self, "open_threshold_rad", 0.6),
                flexion_joints=tuple(flexion_joints),
            )
            self.published_count = 0
            self.rejected_count = 0
            self.joint_publisher = self.create_publisher(JointState, GLOVE_JOINT_STATES, STREAM_QOS)
            self.grasp_publisher = self.create_publisher(GraspState, GLOVE_GRASP, STREAM_QOS)
            self.start_time_s: float | None = None
            if self.source == "relay":
                input_topic = self.declare_parameter("input_topic", "/glove/raw_joint_states").value
                self.create_subscription(JointState, input_topic, self._on_relay, RELAY_QOS)
                self.get_logger().info(f"relaying JointState [{self.input_unit}] from {input_topic}")
                return
            if self.source == "file":
                path = declare_input_file(self, "a glove CSV")
                self.glove: GloveRecording | SyntheticGlove = load_glove_csv(path, unit=self.input_unit)
            else:
                self.glove = SyntheticGlove(
                    grasp_time_s=declare_number(self, "grasp_time_s", 1.0),
                    release_time_s=declare_number(self, "release_time_s", 5.0),
                    joint_names=tuple(self.declare_parameter("joint_names", list(DEFAULT_JOINT_NAMES)).value),
                    open_rad=declare_number(self, "open_rad", 0.1),
                    closed_rad=declare_number(self, "closed_rad", 1.4),
                    total_duration_s=declare_number(self, "duration_s", 6.0),
                )
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
        except (ParameterException, NameValidationException) as error:  # e.g. a wrong type
            raise InputError(f"{self.get_name()}: {error}") from None

    def _publish(self, names: list[str], positions_rad: np.ndarray, stamp, velocities=(), efforts=()) -> None:
        flexion_rad = self.detector.flexion_rad(names, positions_rad)  # validates before anything is sent
        grasping = self.detector.update(flexion_rad)
        joints = JointState()
        joints.header.stamp = stamp
        joints.header.frame_id = self.frame_id
        joints.name = list(names)
        joints.position = [float(v) for v in positions_rad]
        joints.velocity = [float(v) for v in velocities]
        joints.effort = [float(v) for v in efforts]
        grasp = GraspState()
        grasp.header = joints.header
        grasp.grasping = grasping
        grasp.flexion_rad = flexion_rad
        grasp.close_threshold_rad = self.detector.close_threshold_rad
        grasp.open_threshold_rad = self.detector.open_threshold_rad
        self.joint_publisher.publish(joints)
        self.grasp_publisher.publish(grasp)
        self.published_count += 1

    def _on_relay(self, message: JointState) -> None:
        try:
            if len(message.position) != len(message.name):
                raise InputError(f"{len(message.name)} joint names but {len(message.position)} positions")
            positions_rad = joint_positions_to_rad(list(message.position), self.input_unit)
            velocities = joint_positions_to_rad(list(message.velocity), self.input_unit)
            stamp = message.header.stamp if self.stamp_source == "device" else self.get_clock().now().to_msg()
            self._publish(list(message.name), positions_rad, stamp, velocities, list(message.effort))
        except InputError as error:
            self.rejected_count += 1
            if log_due(self, "relay", 1.0):
                self.get_logger().warning(f"rejected joint state from relay (#{self.rejected_count}): {error}")

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        if self.start_time_s is None:
            self.start_time_s = now.nanoseconds * 1e-9
        elapsed_s = now.nanoseconds * 1e-9 - self.start_time_s
        if self.source == "file" and not self.loop and elapsed_s > self.glove.duration_s:
            return
        duration_s = self.glove.duration_s
        motion_s = motion_time_s(elapsed_s, duration_s, self.loop)
        stamp = now.to_msg()
        if self.source == "file" and self.stamp_source == "device" and isinstance(self.glove, GloveRecording):
            stamp = seconds_to_time(recorded_time_s(float(self.glove.times_s[0]), elapsed_s, duration_s, self.loop))
        self._publish(list(self.glove.joint_names), self.glove.positions_at(motion_s), stamp)


def main(args: list[str] | None = None) -> int:
    return run_node(GloveDriver, args)


if __name__ == "__main__":
    sys.exit(main())
