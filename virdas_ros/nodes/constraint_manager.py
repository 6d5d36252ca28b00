"""Constraint manager node: captures assembly relations from part poses and publishes joint specs."""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.time import Time
from scipy.spatial.transform import Rotation

from virdas_msgs.msg import AssemblyEvent, JointSpec, JointSpecArray, PartStateArray
from virdas_ros.core.capture import CaptureEvent, CaptureManager, CaptureSettings
from virdas_ros.core.dof import JointResult
from virdas_ros.core.errors import InputError, VirdasError
from virdas_ros.core.relations import joint_in_parent_frame, load_relations
from virdas_ros.ros import topics
from virdas_ros.ros.conversions import (
    array_to_point, array_to_quaternion, array_to_vector3, pose_to_arrays, wrench_to_arrays,
)
from virdas_ros.ros.lockstep import LockstepAcknowledger
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.subscriptions import take_waiting
from virdas_ros.ros.log_gate import log_due

EVENT_KINDS = {
    "captured": AssemblyEvent.KIND_CAPTURED,
    "released": AssemblyEvent.KIND_RELEASED,
    "joint_formed": AssemblyEvent.KIND_JOINT_FORMED,
    "joint_changed": AssemblyEvent.KIND_JOINT_CHANGED,
    "joint_removed": AssemblyEvent.KIND_JOINT_REMOVED,
    "redundant": AssemblyEvent.KIND_REDUNDANT,
    "conflict": AssemblyEvent.KIND_CONFLICT,
}


def _described(description: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=description)


class ConstraintManagerNode(Node):
    """Follows part states, captures and releases relations, publishes every pair's joint.

    The joint specs are latched (transient local): a late subscriber, or the physics node
    after a restart, gets the current set at once. A restarted manager re-captures the
    relations from the part states it receives, so its state comes back by itself.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__("constraint_manager", **kwargs)
        scene_path = self.declare_parameter("scene", "", _described("scene or assembly YAML file")).value
        settings = CaptureSettings(
            capture_distance_m=self.declare_parameter(
                "capture_distance_m", 0.001, _described("features closer than this are captured [m]")).value,
            capture_angle_rad=self.declare_parameter(
                "capture_angle_rad", 0.05, _described("features more parallel than this are captured [rad]")).value,
            release_force_n=self.declare_parameter(
                "release_force_n", 5.0, _described("pull-off force that releases a relation [N]")).value,
        )
        update_rate_hz = self.declare_parameter(
            "update_rate_hz", 100.0, _described("highest rate at which part states are analysed [Hz]")).value
        self._frame_id = self.declare_parameter("frame_id", topics.SCENE_FRAME, _described("scene frame")).value
        if not scene_path:
            raise VirdasError("constraint_manager: parameter 'scene' (a scene or assembly YAML file) is required")
        self._min_interval_ns = int(1e9 / update_rate_hz) if update_rate_hz > 0 else 0

        self._joint_publisher = self.create_publisher(JointSpecArray, topics.JOINT_SPECS, topics.LATCHED_QOS)
        self._event_publisher = self.create_publisher(AssemblyEvent, topics.ASSEMBLY_EVENTS, topics.EVENT_QOS)

        relations = load_relations(scene_path)
        for line in relations.rejected:
            self.get_logger().error(f"rejected relation: {line}")
            self._publish_event(AssemblyEvent.KIND_REJECTED_INPUT, message=line)
        self._capture = CaptureManager(relations.features, list(relations.constraints.values()), settings)
        # Only parts that carry features take part in capture; the others are not this node's.
        self._known_parts = {feature.part for feature in relations.features.values()}
        self._part2scene = {part: pose for part, pose in relations.part2scene.items() if part in self._known_parts}
        self._part_quaternions: dict[str, np.ndarray] = {}
        self._force_world_n: dict[str, np.ndarray] = {}
        self._last_update_ns: int | None = None
        self.get_logger().info(
            f"serving {len(relations.constraints)} constraints between {len(self._known_parts)} parts from {scene_path}"
            + (f" ({len(relations.rejected)} rejected)" if relations.rejected else ""))

        self._handle(self._capture.update(self._part2scene), Time(nanoseconds=0))
        self._publish_joints()

        states = self.create_subscription(PartStateArray, topics.PART_STATES, self._on_part_states, topics.STREAM_QOS)
        self._wrench_subscription = self.create_subscription(
            WrenchStamped, topics.HAND_WRENCH, self._on_wrench, topics.STREAM_QOS)
        # On simulated time the bag player waits until the part states are acted on (docs/simulated-time.md).
        self._lockstep = (LockstepAcknowledger(self, [states.topic_name])
                          if self.get_parameter("use_sim_time").value else None)
        self._part_states_topic = states.topic_name

    # -- inputs -------------------------------------------------------------------------------

    def _on_part_states(self, message: PartStateArray) -> None:
        if self._lockstep is None:
            self._update(message)
            return
        # The wrench sent before these states belongs to the time before them, whichever the executor serves first.
        for waiting in take_waiting(self._wrench_subscription):
            self._on_wrench(waiting)
        try:
            self._update(message)
        finally:
            self._lockstep.ack(self._part_states_topic, message.header.stamp)

    def _update(self, message: PartStateArray) -> None:
        if message.header.stamp.sec < 0:  # rclpy Time refuses negative times
            self._reject(f"part states rejected: negative stamp ({message.header.stamp.sec} s)")
            return
        stamp_ns = Time.from_msg(message.header.stamp).nanoseconds
        poses = {}
        for state in message.parts:
            if state.name not in self._known_parts:
                continue  # parts without relations are not this node's business
            try:
                position_m, quaternion_xyzw = pose_to_arrays(state.pose, f"part {state.name!r} pose")
            except InputError as error:
                self._reject(f"part states rejected: {error}")
                return
            poses[state.name] = (position_m, quaternion_xyzw)
        for name, (_, quaternion_xyzw) in poses.items():
            self._part_quaternions[name] = quaternion_xyzw
        self._part2scene.update(poses)
        # Throttle on the message stamps, not on a timer, so that a replay is deterministic.
        if self._last_update_ns is not None and 0 <= stamp_ns - self._last_update_ns < self._min_interval_ns:
            return
        self._last_update_ns = stamp_ns
        try:
            events = self._capture.update(poses, self._force_world_n)
        except VirdasError as error:
            self._reject(f"capture update failed: {error}")
            return
        self._handle(events, Time.from_msg(message.header.stamp))

    def _on_wrench(self, message: WrenchStamped) -> None:
        part = message.header.frame_id
        if part in self._known_parts:
            try:
                force_part_n, _ = wrench_to_arrays(message.wrench, f"wrench on {part!r}")
            except InputError as error:  # rejected: the last valid force stays
                self._reject(str(error))
                return
        self._force_world_n = {}
        if not part or part not in self._known_parts:
            return
        quaternion_xyzw = self._part_quaternions.get(part, np.array([0.0, 0.0, 0.0, 1.0]))
        self._force_world_n = {part: Rotation.from_quat(quaternion_xyzw).apply(force_part_n)}

    # -- outputs ------------------------------------------------------------------------------

    def _handle(self, events: list[CaptureEvent], stamp: Time) -> None:
        joints_changed = False
        for event in events:
            # One call site per severity: rclpy refuses a second severity at the same line (ValueError).
            if event.kind == "conflict":
                self.get_logger().warning(f"{event.kind}: {event.message}")
            else:
                self.get_logger().info(f"{event.kind}: {event.message}")
            self._publish_event(
                EVENT_KINDS[event.kind], parts=[event.parent, event.child],
                constraints=list(event.constraints), joint_type=event.joint or "", message=event.message,
                stamp=stamp)
            joints_changed |= event.kind in ("joint_formed", "joint_changed", "joint_removed")
        if joints_changed:
            self._publish_joints(stamp)

    def _publish_joints(self, stamp: Time | None = None) -> None:
        message = JointSpecArray()
        message.header.frame_id = self._frame_id
        message.header.stamp = (stamp or self.get_clock().now()).to_msg()
        message.joints = [joint_spec_message(result) for _, result in sorted(self._capture.joints.items())]
        self._joint_publisher.publish(message)

    def _publish_event(self, kind: int, *, parts=(), constraints=(), joint_type: str = "",
                       message: str = "", stamp: Time | None = None) -> None:
        event = AssemblyEvent(kind=kind, source=self.get_name(), parts=list(parts),
                              constraints=list(constraints), joint_type=joint_type, value=math.nan,
                              message=message)
        event.header.frame_id = self._frame_id
        event.header.stamp = (stamp or self.get_clock().now()).to_msg()
        event.pose.orientation.w = 1.0
        self._event_publisher.publish(event)

    def _reject(self, text: str) -> None:
        if log_due(self, "reject", 1.0):
            self.get_logger().error(text)
        self._publish_event(AssemblyEvent.KIND_REJECTED_INPUT, message=text)


def joint_spec_message(result: JointResult) -> JointSpec:
    """A JointSpec with the result's geometry in the parent frame; unset ranges are [-inf, inf]."""
    geometry = joint_in_parent_frame(result)
    spec = JointSpec(
        name=f"{result.parent}__{result.child}", type=result.joint, parent=result.parent, child=result.child,
        rotation_class=result.motion.rotation, translation_class=result.motion.translation, dof=result.dof,
        constraints=list(result.strong), weak_constraints=list(result.weak),
        redundant_constraints=sorted({name for f in result.findings if f.kind == "redundant" for name in f.constraints}),
    )
    if geometry.axis_direction is not None:
        spec.axis_point = array_to_point(geometry.axis_point)
        spec.axis_direction = array_to_vector3(geometry.axis_direction)
    if geometry.plane_normal is not None:
        spec.plane_point = array_to_point(geometry.plane_point)
        spec.plane_normal = array_to_vector3(geometry.plane_normal)
    if geometry.center is not None:
        spec.center = array_to_point(geometry.center)
    limits = result.limits
    translation = limits.translation_m if limits and limits.translation_m else (-math.inf, math.inf)
    rotation = limits.rotation_rad if limits and limits.rotation_rad else (-math.inf, math.inf)
    spec.translation_lower_m, spec.translation_upper_m = (float(v) for v in translation)
    spec.rotation_lower_rad, spec.rotation_upper_rad = (float(v) for v in rotation)
    spec.child2parent.position = array_to_point(geometry.child2parent_position_m)
    spec.child2parent.orientation = array_to_quaternion(geometry.child2parent_quaternion_xyzw)
    return spec


def main(args: list[str] | None = None) -> int:
    return run_node(ConstraintManagerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
