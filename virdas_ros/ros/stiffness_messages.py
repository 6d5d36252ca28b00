"""The stiffness controller node's messages to and from the core's data, and its publishers: spring, wrench, state, events."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from virdas_msgs.msg import AssemblyEvent, HandSpring, HandWrench, JointSpecArray
from virdas_msgs.msg import StiffnessState as StiffnessStateMsg

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import QUATERNION_NORM_TOLERANCE, as_unit_quaternion, as_vector3
from virdas_ros.core.grasp_selection import PartSample
from virdas_ros.core.joint_motion import JointGeometry
from virdas_ros.core.stiffness import SpringCommand, StiffnessState
from virdas_ros.ros.conversions import (
    joint_geometry,
    arrays_to_pose, pose_to_arrays,
)
from virdas_ros.ros.log_gate import log_due
from virdas_ros.ros.cdr import HandSpringEncoder, HandWrenchEncoder, StiffnessStateEncoder, decode_part_states
from virdas_ros.ros.topics import ASSEMBLY_EVENTS, EVENT_QOS, HAND_SPRING, HAND_WRENCH, STIFFNESS_STATE, STREAM_QOS

_IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])
_ZERO3 = np.zeros(3)
_NO_SPRING = SpringCommand(_ZERO3, _IDENTITY_XYZW, 0.0, 0.0, 0.0, 0.0, _ZERO3, _ZERO3)  # nothing held


def hand_pose_arrays(message: PoseStamped, frame_id: str) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) [m] and unit quaternion (4,) xyzw of a hand pose in ``frame_id`` (or unnamed); InputError otherwise."""
    if message.header.frame_id not in ("", frame_id):
        raise InputError(f"hand pose is in frame {message.header.frame_id!r}, expected {frame_id!r}")
    return pose_to_arrays(message.pose, "hand pose")


def part_sample_from_row(name: str, row: np.ndarray, fixed: bool, constrained: bool, stamp: Time) -> PartSample:
    """A validated sample of one part from its (16,) row (``ros/cdr.DecodedPartStates``); InputError
    for a non-finite pose, COM or twist, or a non-unit quaternion."""
    position_m = as_vector3(row[0:3], f"part {name!r} pose position")
    quat_xyzw = as_unit_quaternion(row[3:7], f"part {name!r} pose orientation")
    com_m, twist = row[13:16].copy(), np.concatenate([row[10:13], row[7:10]])  # twist (omega, v)
    if not (np.all(np.isfinite(com_m)) and np.all(np.isfinite(twist))):
        raise InputError(f"part {name!r}: non-finite com {com_m.tolist()} or twist {twist.tolist()}")
    return PartSample(position_m, quat_xyzw, com_m, twist, fixed, constrained, stamp)


def read_part_samples(data: bytes, known_parts, samples: dict[str, PartSample]) -> tuple[Time, list[tuple[str, str]]]:
    """Each known part's state in the serialized PartStateArray ``data`` into ``samples``, where it is valid (a bad
    one keeps the previous sample); the array's stamp (zero if unreadable) and the rejections as (text, key), one
    key per part and kind, for reporting each once."""
    try:
        states = decode_part_states(data)
    except InputError as error:
        return Time(), [(f"part states rejected: {error}", "unreadable")]
    rejected = []
    stamp = Time(sec=states.sec, nanosec=states.nanosec)
    # Every row checked at once (finite, unit quaternion); part_sample_from_row names what is wrong with a bad one.
    values = states.values
    norms = np.sqrt(np.einsum("ij,ij->i", values[:, 3:7], values[:, 3:7]))
    valid = np.isfinite(values).all(axis=1) & (np.abs(norms - 1.0) <= QUATERNION_NORM_TOLERANCE)
    for k, (name, row, fixed, constrained) in enumerate(zip(states.names, values, states.fixed, states.constrained)):
        if name not in known_parts:
            rejected.append((f"part state for unknown part {name!r} ignored; the scene has "
                             f"{', '.join(sorted(known_parts))}", f"unknown:{name}"))
        elif valid[k]:
            samples[name] = PartSample(row[0:3], row[3:7] / norms[k], row[13:16], np.concatenate([row[10:13], row[7:10]]),
                                       fixed, constrained, stamp)
        else:
            try:
                samples[name] = part_sample_from_row(name, row, fixed, constrained, stamp)
            except InputError as error:
                rejected.append((f"rejected part state: {error}; keeping the previous one", f"bad:{name}"))
    return stamp, rejected


def joint_geometries(message: JointSpecArray, known_parts) -> tuple[list[JointGeometry], list[str]]:
    """The joints of a JointSpecArray whose parts are known, and a line for each joint that names an unknown one."""
    joints, rejected = [], []
    for spec in message.joints:
        unknown = [name for name in (spec.parent, spec.child) if name != "world" and name not in known_parts]
        if unknown:
            rejected.append(f"joint {spec.name!r} names unknown part(s) {unknown}; ignored")
            continue
        joints.append(joint_geometry(spec))
    return joints, rejected


def event_message(stamp: Time, frame_id: str, kind: int, source: str, text: str, part: str | None = None,
                  value: float = math.nan, pose: PartSample | None = None) -> AssemblyEvent:
    """An AssemblyEvent about ``part`` (if any), with the part's pose (if known)."""
    event = AssemblyEvent()
    event.header.stamp, event.header.frame_id = stamp, frame_id
    event.kind, event.source, event.message, event.value = kind, source, text, float(value)
    event.parts = [part] if part else []
    if pose is not None:
        event.pose = arrays_to_pose(pose.position_m, pose.quat_xyzw)
    return event


class StiffnessOutputs:
    """The stiffness controller's publishers and what it publishes on them; rejected inputs are logged and raised as events."""

    def __init__(self, node: Node, frame_id: str, spring_in_physics: bool, geometric: bool) -> None:
        self._node, self.frame_id, self.spring_in_physics, self.geometric = node, frame_id, spring_in_physics, geometric
        self.wrench_publisher = node.create_publisher(HandWrench, HAND_WRENCH, STREAM_QOS)
        self.spring_publisher = node.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
        self.state_publisher = node.create_publisher(StiffnessStateMsg, STIFFNESS_STATE, STREAM_QOS)
        # Events as every events publisher should offer them (transient local, deep): a recorder that met
        # the constraint manager's first subscribes transient local, and a volatile publisher is then unheard.
        self.event_publisher = node.create_publisher(AssemblyEvent, ASSEMBLY_EVENTS, EVENT_QOS)
        self.rejected_count = 0
        self._reported: set[str] = set()
        # Spring, wrench and state go out with every hand pose, as bytes (ros/cdr.py: a few us against tens for rclpy).
        self._springs, self._wrenches = HandSpringEncoder(frame_id), HandWrenchEncoder(frame_id)
        self._states = StiffnessStateEncoder(frame_id)

    def spring(self, stamp: Time, part: str, spring: SpringCommand, carried_n: np.ndarray, sample: PartSample) -> None:
        """The spring of this update, for the physics to evaluate at every step (published as soon as it is known)."""
        if self.spring_in_physics:
            sample_stamp = (sample.stamp.sec, sample.stamp.nanosec) if isinstance(sample.stamp, Time) else (0, 0)
            self.spring_publisher.publish(self._springs.encode(stamp.sec, stamp.nanosec, part, spring, carried_n,
                                                               self.geometric, sample_stamp, sample.com_m, sample.quat_xyzw))

    def wrench(self, stamp: Time, part: str, force_world_n: np.ndarray, torque_world_nm: np.ndarray) -> None:
        self.wrench_publisher.publish(self._wrenches.encode(stamp.sec, stamp.nanosec, part, force_world_n, torque_world_nm))

    def zero_wrench(self, stamp: Time, held: str | None) -> None:
        """No force: on the held part, or (nothing held) on none, the physics' spring emptied too."""
        if held is None and self.spring_in_physics:
            self.spring_publisher.publish(self._springs.encode(stamp.sec, stamp.nanosec, "", _NO_SPRING, _ZERO3,
                                                               self.geometric, (0, 0), _ZERO3, _IDENTITY_XYZW))
        self.wrench(stamp, held or "", _ZERO3, _ZERO3)

    def state(self, stamp: Time, state: StiffnessState | None, force_world_n: np.ndarray | None = None,
              torque_world_nm: np.ndarray | None = None) -> None:
        """The stiffness state (``state`` None: nothing held) with the wrench's magnitudes (None: no wrench)."""
        # math.sqrt of the dot product: np.linalg.norm's own formula, without its dispatch
        force_n = 0.0 if force_world_n is None or state is None else math.sqrt(float(force_world_n.dot(force_world_n)))
        torque_nm = 0.0 if torque_world_nm is None or state is None else math.sqrt(float(torque_world_nm.dot(torque_world_nm)))
        self.state_publisher.publish(self._states.encode(stamp.sec, stamp.nanosec, state, force_n, torque_nm))

    def event(self, kind: int, stamp: Time, text: str, part: str | None = None, value: float = math.nan,
              pose: PartSample | None = None) -> None:
        self.event_publisher.publish(event_message(stamp, self.frame_id, kind, self._node.get_name(), text, part, value, pose))

    def stamp_or_now(self, stamp: Time) -> Time:
        """``stamp``, or the node's clock now for an unset (zero) one."""
        return stamp if (stamp.sec or stamp.nanosec) else self._node.get_clock().now().to_msg()

    def reject(self, text: str, stamp: Time, throttle_s: float | None = None, once: str | None = None) -> None:
        """Log a rejected input and raise a REJECTED_INPUT event; ``throttle_s`` for streams that may repeat at rate;
        ``once`` for a recurring fault (one per part-state stream at 1 kHz): one event and a log a second."""
        self.rejected_count += 1
        if once not in self._reported:
            if once is not None:
                self._reported.add(once)
            self.event(AssemblyEvent.KIND_REJECTED_INPUT, self.stamp_or_now(stamp), text)
        throttle_s, key = (1.0, f"reject_once:{once}") if once is not None else (throttle_s, "reject")
        if throttle_s is None or log_due(self._node, key, throttle_s):
            self._node.get_logger().warning(text)
