"""Constraint manager node: captures assembly relations from part poses, publishes joint specs, takes relation edits."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.time import Time

from virdas_msgs.msg import (
    AssemblyConstraint, AssemblyEvent, ConstraintRequest, HandWrench, JointSpec, JointSpecArray, PartStateArray,
)
from virdas_msgs.srv import EditConstraint
from virdas_ros.core.capture import EVENT_KINDS as CAPTURE_EVENT_KINDS
from virdas_ros.core.capture import CaptureEvent, CaptureSettings
from virdas_ros.core.dof import JointResult
from virdas_ros.core.errors import InputError, VirdasError
from virdas_ros.core.geometry import as_unit_quaternion, as_vector3
from virdas_ros.core.joint_ranges import JointRanges
from virdas_ros.core.relation_edits import EditRequest, LiveRelations, feature_of, load_live_relations
from virdas_ros.core.relations import joint_in_parent_frame
from virdas_ros.ros import topics
from virdas_ros.ros.conversions import (
    array_to_point, array_to_quaternion, array_to_vector3, wrench_to_arrays,
)
from virdas_ros.ros.lockstep import LockstepAcknowledger
from virdas_ros.ros.names import EVENT_KIND_NUMBERS
from virdas_ros.ros.cdr import header_stamp
from virdas_ros.ros.cdr import decode_part_states
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.subscriptions import PolledStreams, take_newest, take_waiting
from virdas_ros.ros.log_gate import log_due

EVENT_KINDS = {kind: EVENT_KIND_NUMBERS[kind] for kind in CAPTURE_EVENT_KINDS}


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

        self._request_publisher = self.create_publisher(
            ConstraintRequest, topics.CONSTRAINT_REQUESTS, topics.EVENT_QOS)

        self._live: LiveRelations = load_live_relations(scene_path, settings)
        for line in self._live.rejected:
            self.get_logger().error(f"rejected relation: {line}")
            self._publish_event(AssemblyEvent.KIND_REJECTED_INPUT, message=line)
        # Only parts that carry features take part in capture; the others are not this node's.
        self._known_parts = self._live.parts
        self._force_world_n: dict[str, np.ndarray] = {}
        self._last_update_ns: int | None = None
        self.get_logger().info(
            f"serving {len(self._live.constraints)} constraints between {len(self._known_parts)} parts from {scene_path}"
            + (f" ({len(self._live.rejected)} rejected)" if self._live.rejected else "")
            + (f", ranges of {len(self._live.declared)} declared joints" if self._live.declared else ""))

        self._handle(self._live.initial_events, Time(nanoseconds=0))
        self._publish_joints()
        self._edit_service = self.create_service(EditConstraint, topics.EDIT_CONSTRAINT, self._on_edit)

        self._lockstep: LockstepAcknowledger | None = None
        self._polled: PolledStreams | None = None
        if self.get_parameter("use_sim_time").value or update_rate_hz <= 0:
            # Every part state is looked at (raw: of 1 kHz states only those due for an analysis are deserialized).
            states = self.create_subscription(PartStateArray, topics.PART_STATES, self._on_part_states,
                                              topics.STREAM_QOS, raw=True)
            self._wrench_subscription = self.create_subscription(
                HandWrench, topics.HAND_WRENCH, self._on_wrench, topics.STREAM_QOS)
            if self.get_parameter("use_sim_time").value:  # the player waits until the states are acted on
                self._lockstep = LockstepAcknowledger(self, [states.topic_name])
        else:
            # Live: the newest states and wrench, taken at update_rate_hz; no executor wake-up per message.
            self._polled = PolledStreams(self)
            states = self._polled.subscribe(PartStateArray, topics.PART_STATES, raw=True)
            self._wrench_subscription = self._polled.subscribe(HandWrench, topics.HAND_WRENCH)
            self.create_timer(1.0 / update_rate_hz, self._on_update_timer)
        self._states_subscription, self._part_states_topic = states, states.topic_name

    # -- inputs -------------------------------------------------------------------------------

    def _on_part_states(self, data: bytes) -> None:
        if self._lockstep is None:
            self._update(data)
            return
        # The wrench sent before these states belongs to the time before them, whichever the executor serves first.
        for waiting in take_waiting(self._wrench_subscription):
            self._on_wrench(waiting)
        sec, nanosec = header_stamp(data)
        try:
            self._update(data)
        finally:
            self._lockstep.ack(self._part_states_topic, TimeMsg(sec=sec, nanosec=nanosec))

    def _on_update_timer(self) -> None:
        wrench = take_newest(self._wrench_subscription)
        if wrench is not None:
            self._on_wrench(wrench)
        data = take_newest(self._states_subscription)
        if data is not None:
            self._update(data, throttled=False)

    def _update(self, data: bytes, throttled: bool = True) -> None:
        sec, nanosec = header_stamp(data)
        if sec < 0:  # rclpy Time refuses negative times
            self._reject(f"part states rejected: negative stamp ({sec} s)")
            return
        stamp_ns = sec * 1_000_000_000 + nanosec
        # Throttle on the message stamps, not on a timer, so that a replay is deterministic.
        if throttled and self._last_update_ns is not None and 0 <= stamp_ns - self._last_update_ns < self._min_interval_ns:
            return
        try:
            states = decode_part_states(data)
        except InputError as error:
            self._reject(f"part states rejected: {error}")
            return
        poses = {}
        for name, row in zip(states.names, states.values):
            if name not in self._known_parts:
                continue  # parts without relations are not this node's business
            try:
                poses[name] = (as_vector3(row[0:3], f"part {name!r} pose position"),
                               as_unit_quaternion(row[3:7], f"part {name!r} pose orientation"))
            except InputError as error:
                self._reject(f"part states rejected: {error}")
                return
        self._last_update_ns = stamp_ns
        try:
            events = self._live.capture.update(poses, self._force_world_n)
        except VirdasError as error:
            self._reject(f"capture update failed: {error}")
            return
        self._handle(events, Time.from_msg(TimeMsg(sec=sec, nanosec=nanosec)))

    def _on_wrench(self, message: HandWrench) -> None:
        part = message.part
        if part in self._known_parts:
            try:
                force_world_n, _ = wrench_to_arrays(message.wrench, f"wrench on {part!r}")
            except InputError as error:  # rejected: the last valid force stays
                self._reject(str(error))
                return
        self._force_world_n = {part: force_world_n} if part and part in self._known_parts else {}

    def _on_edit(self, request: EditConstraint.Request, response: EditConstraint.Response) -> EditConstraint.Response:
        edit = edit_request(request)
        outcome = self._live.edit(edit)
        stamp = self.get_clock().now()
        if outcome.accepted:
            if edit.operation != "list":
                self.get_logger().info(f"edit accepted: {outcome.reason}")
        else:
            self.get_logger().warning(f"edit refused: {outcome.reason}")
            self._publish_event(AssemblyEvent.KIND_REJECTED_INPUT, constraints=[edit.name] if edit.name else [],
                                message=f"{edit.operation} refused: {outcome.reason}", stamp=stamp)
        record = ConstraintRequest(source=self.get_name(), operation=request.operation, constraint=request.constraint,
                                   rotation_range_rad=list(request.rotation_range_rad),
                                   translation_range_m=list(request.translation_range_m),
                                   accepted=outcome.accepted, reason=outcome.reason)
        record.header.frame_id = self._frame_id
        record.header.stamp = stamp.to_msg()
        self._request_publisher.publish(record)
        changed = outcome.accepted and edit.operation != "list"
        if changed:
            self._handle(outcome.events, stamp, publish=False)
        joints = self._joint_specs(stamp, report=changed)
        if changed:
            self._publish_joints(stamp, joints)  # a weak flag or a redundant relation changes the spec, not always the joint
        response.accepted = outcome.accepted
        response.reason = outcome.reason
        response.constraints = [self._constraint_message(c) for _, c in sorted(self._live.constraints.items())]
        response.active = sorted(self._live.capture.active)
        response.joints = joints
        return response

    def _constraint_message(self, constraint) -> AssemblyConstraint:
        message = AssemblyConstraint(name=constraint.name, type=constraint.type, offset_m=float(constraint.offset_m),
                                     weak=bool(constraint.weak))
        for side, feature_name in (("a", constraint.a), ("b", constraint.b)):
            kind, point, direction = feature_of(self._live.features, feature_name)
            setattr(message, f"part_{side}", self._live.features[feature_name].part)
            setattr(message, f"feature_{side}", feature_name)
            setattr(message, f"feature_{side}_kind", kind)
            setattr(message, f"feature_{side}_point_part", array_to_point(point))
            setattr(message, f"feature_{side}_direction_part", array_to_vector3(direction))
        return message

    # -- outputs ------------------------------------------------------------------------------

    def _handle(self, events: list[CaptureEvent], stamp: Time, publish: bool = True) -> None:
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
        if joints_changed and publish:
            self._publish_joints(stamp)

    def _publish_joints(self, stamp: Time | None = None, joints: list[JointSpec] | None = None) -> None:
        message = JointSpecArray()
        message.header.frame_id = self._frame_id
        message.header.stamp = (stamp or self.get_clock().now()).to_msg()
        message.joints = self._joint_specs(stamp) if joints is None else joints
        self._joint_publisher.publish(message)

    def _joint_specs(self, stamp: Time | None = None, report: bool = True) -> list[JointSpec]:
        """Every joint's spec with its ranges; ``report``: raise a conflict event where a relation's limits gave way."""
        specs = []
        for _, result in sorted(self._live.capture.joints.items()):
            ranges, problem = self._live.ranges_of(result)
            if problem is not None and report:
                self.get_logger().warning(f"conflict: {problem}")
                self._publish_event(AssemblyEvent.KIND_CONFLICT, parts=[result.parent, result.child],
                                    constraints=list(result.strong), joint_type=result.joint, message=problem,
                                    stamp=stamp)
            specs.append(joint_spec_message(result, ranges))
        return specs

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

    def destroy_node(self) -> None:
        if self._polled is not None:
            self._polled.destroy()
        super().destroy_node()


def edit_request(request: EditConstraint.Request) -> EditRequest:
    """The core's EditRequest of a service request (features by name; their geometry fields are not read)."""
    constraint = request.constraint
    return EditRequest(
        operation=request.operation.strip().lower(), name=constraint.name, type=constraint.type,
        feature_a=constraint.feature_a, feature_b=constraint.feature_b, part_a=constraint.part_a,
        part_b=constraint.part_b, offset_m=float(constraint.offset_m), weak=bool(constraint.weak),
        rotation_range_rad=tuple(float(v) for v in request.rotation_range_rad),
        translation_range_m=tuple(float(v) for v in request.translation_range_m))


def joint_spec_message(result: JointResult, ranges: JointRanges | None = None) -> JointSpec:
    """A JointSpec with the result's geometry in the parent frame and ``ranges`` (default: the
    result's own limits); unset ranges are [-inf, inf]."""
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
    if ranges is None:
        limits = result.limits
        ranges = JointRanges(limits.rotation_rad if limits and limits.rotation_rad else (-math.inf, math.inf),
                             limits.translation_m if limits and limits.translation_m else (-math.inf, math.inf))
    translation, rotation = ranges.translation_m, ranges.rotation_rad
    spec.translation_lower_m, spec.translation_upper_m = (float(v) for v in translation)
    spec.rotation_lower_rad, spec.rotation_upper_rad = (float(v) for v in rotation)
    spec.child2parent.position = array_to_point(geometry.child2parent_position_m)
    spec.child2parent.orientation = array_to_quaternion(geometry.child2parent_quaternion_xyzw)
    return spec


def main(args: list[str] | None = None) -> int:
    return run_node(ConstraintManagerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
