"""Tracker driver node: publishes the hand pose (PoseStamped, metres, z up) from a relay, a file or a synthetic motion."""

from __future__ import annotations

import math
import sys

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from virdas_ros.core.errors import InputError
from virdas_ros.core.trajectory import (
    SYNTHETIC_MOTIONS,
    ApproachInsertMotion,
    CircleMotion,
    FrameConversion,
    Motion,
    TrajectoryMotion,
    load_trajectory,
    motion_time_s,
    recorded_time_s,
)
from virdas_ros.ros.conversions import array_to_point, array_to_quaternion, seconds_to_time
from virdas_ros.ros.parameters import (
    declare_choice, declare_driver_settings, declare_input_file, declare_number, declare_vector3,
)
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.topics import HAND_POSE, RELAY_QOS, SCENE_FRAME, STREAM_QOS
from virdas_ros.ros.log_gate import log_due

INPUT_TYPES = {"PoseStamped": PoseStamped, "TransformStamped": TransformStamped}
CATCH_UP_S = 0.1  # a late timer tick publishes the samples it missed, at most this much of them


class TrackerDriver(Node):
    """Publishes ``/hand/pose``; see docs/bags-and-drivers.md for every parameter."""

    def __init__(self, *, context=None, node_name: str = "tracker_driver", **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        try:
            self.source, self.frame_id, self.rate_hz, self.stamp_source, self.loop = \
                declare_driver_settings(self, SCENE_FRAME)
            self.conversion = FrameConversion.from_names(
                position_unit=self.declare_parameter("position_unit", "m").value,
                axis_convention=self.declare_parameter("axis_convention", "z_up").value,
                axis_matrix=self.declare_parameter("axis_matrix", Parameter.Type.DOUBLE_ARRAY).value,
                position_scale=declare_number(self, "position_scale", 1.0),
            )
            self.published_count = 0
            self.rejected_count = 0
            self.skipped_count = 0  # timer samples older than CATCH_UP_S when a late tick came
            self.last_sample_index = -1
            self.publisher = self.create_publisher(PoseStamped, HAND_POSE, STREAM_QOS)
            self.motion: Motion | None = None
            self.start_time_s: float | None = None
            if self.source == "relay":
                input_topic = self.declare_parameter("input_topic", "/mocap/pose").value
                input_type = declare_choice(self, "input_type", "PoseStamped", tuple(INPUT_TYPES))
                self.create_subscription(INPUT_TYPES[input_type], input_topic, self._on_relay, RELAY_QOS)
                self.get_logger().info(f"relaying {input_type} from {input_topic} to {HAND_POSE}")
                return
            if self.source == "file":
                self.trajectory = load_trajectory(declare_input_file(self, "a TUM or CSV trajectory"))
                self.motion = TrajectoryMotion(self.trajectory)
            else:
                self.motion = self._synthetic_motion()
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
            self.get_logger().info(f"publishing {self.source} poses on {HAND_POSE} at {self.rate_hz} Hz "
                                   f"({self.motion.duration_s:.3f} s{' looped' if self.loop else ''})")
        except (ParameterException, NameValidationException) as error:  # e.g. a wrong type
            raise InputError(f"{self.get_name()}: {error}") from None

    def _synthetic_motion(self) -> Motion:
        name = declare_choice(self, "motion", "approach_insert", tuple(SYNTHETIC_MOTIONS))
        if name == "circle":
            return CircleMotion(
                center_m=declare_vector3(self, "center_m", [0.0, 0.0, 0.10]),
                radius_m=declare_number(self, "radius_m", 0.05),
                period_s=declare_number(self, "period_s", 4.0),
            )
        defaults = ApproachInsertMotion()
        return ApproachInsertMotion(
            start_m=declare_vector3(self, "start_m", list(defaults.start_m)),
            end_m=declare_vector3(self, "end_m", list(defaults.end_m)),
            move_start_s=declare_number(self, "move_start_s", defaults.move_start_s),
            move_duration_s=declare_number(self, "move_duration_s", defaults.move_duration_s),
            total_duration_s=declare_number(self, "duration_s", defaults.total_duration_s),
        )

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish(self, position_m: np.ndarray, quaternion_xyzw: np.ndarray, stamp: Time) -> None:
        message = PoseStamped()
        message.header.stamp = stamp
        message.header.frame_id = self.frame_id
        message.pose.position = array_to_point(position_m)
        message.pose.orientation = array_to_quaternion(quaternion_xyzw)
        self.publisher.publish(message)
        self.published_count += 1

    def _on_relay(self, message: PoseStamped | TransformStamped) -> None:
        if isinstance(message, TransformStamped):
            t, q = message.transform.translation, message.transform.rotation
        else:
            t, q = message.pose.position, message.pose.orientation
        try:
            position_m, quaternion_xyzw = self.conversion.apply([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
        except InputError as error:
            self.rejected_count += 1
            if log_due(self, "relay", 1.0):
                self.get_logger().warning(f"rejected pose from relay (#{self.rejected_count}): {error}")
            return
        stamp = message.header.stamp if self.stamp_source == "device" else self.get_clock().now().to_msg()
        self._publish(position_m, quaternion_xyzw, stamp)

    def _on_timer(self) -> None:
        """Publish every sample due since the last tick, each with its own time.

        The timer alone does not keep the rate: an rclpy timer at 1 kHz fired only 752 times a
        second on a loaded 2-core machine (the soak). The samples lie on the grid start + k /
        rate_hz, and a late tick publishes the ones it missed, up to CATCH_UP_S of them; older
        ones (a stall) are skipped and counted in ``skipped_count``, not sent stale.
        """
        now_s = self._now_s()
        if self.start_time_s is None or now_s < self.start_time_s + self.last_sample_index / self.rate_hz:
            # the first tick, or the clock went back (a /clock restarted): a new grid from now
            self.start_time_s, self.last_sample_index = now_s, -1
        due_index = math.floor((now_s - self.start_time_s) * self.rate_hz + 1e-9)
        first_index = max(self.last_sample_index + 1, due_index - max(1, round(CATCH_UP_S * self.rate_hz)) + 1)
        if first_index > self.last_sample_index + 1:
            skipped = first_index - self.last_sample_index - 1
            self.skipped_count += skipped
            if log_due(self, "skipped", 1.0):
                self.get_logger().warning(f"{skipped} samples skipped after a stall ({self.skipped_count} in all)")
        for index in range(first_index, due_index + 1):
            self._publish_sample(index)
        self.last_sample_index = max(self.last_sample_index, due_index)

    def _publish_sample(self, index: int) -> None:
        motion, start_time_s = self.motion, self.start_time_s
        if motion is None or start_time_s is None:  # the timer runs only with a motion and sets the start first
            raise RuntimeError("tracker driver: a sample is due without a motion or a start time")
        elapsed_s = index / self.rate_hz
        duration_s = motion.duration_s
        if not self.loop and elapsed_s > duration_s and self.source == "file":
            return  # a file plays once unless looped; synthetic motions hold their last pose
        motion_s = motion_time_s(elapsed_s, duration_s, self.loop)
        position_src, quaternion_src = motion.pose_at(motion_s)
        if self.source == "file":
            position_m, quaternion_xyzw = self.conversion.apply(position_src, quaternion_src)
        else:
            position_m, quaternion_xyzw = position_src, quaternion_src  # synthetic: already metres, z up
        if self.stamp_source == "device" and self.source == "file":
            stamp = seconds_to_time(recorded_time_s(self.trajectory.start_s, elapsed_s, duration_s, self.loop))
        else:
            stamp = seconds_to_time(start_time_s + elapsed_s)  # the sample's time on the node clock
        self._publish(position_m, quaternion_xyzw, stamp)

def main(args: list[str] | None = None) -> int:
    return run_node(TrackerDriver, args)


if __name__ == "__main__":
    sys.exit(main())
