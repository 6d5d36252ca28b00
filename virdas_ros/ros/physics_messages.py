"""The physics node's messages to and from the engine's data: joint specs, hand springs, recorded inputs,
part states, contacts, markers and events."""

from __future__ import annotations

import functools

import math
from collections.abc import Callable, Collection, Iterable, Mapping

import numpy as np
from builtin_interfaces.msg import Duration, Time
from std_msgs.msg import ColorRGBA
from virdas_msgs.msg import (
    AssemblyEvent, ContactConstraint, ContactConstraintArray, HandSpring, HandWrench, JointSpecArray,
)
from visualization_msgs.msg import Marker, MarkerArray

from virdas_ros.core.coupling import HandSpring as Spring
from virdas_ros.core.errors import InputError, PhysicsError, VirdasError
from virdas_ros.core.joint_motion import WORLD, JointDef, joint_in_world
from virdas_ros.core.joint_ranges import Declared, RangeConflict, bounded_joint
from virdas_ros.physics.interface import PartOutputs, PhysicsEngine
from virdas_ros.physics.scene_loader import LoadedPart
from virdas_ros.ros.conversions import (
    joint_geometry, array_to_point, array_to_vector3, arrays_to_pose, point_to_array, quaternion_to_array, time_to_seconds,
    wrench_to_arrays,
)
from virdas_ros.ros.cdr import DecodedHandSpring, PartStatesEncoder
from virdas_ros.ros.topics import HAND_SPRING, HAND_WRENCH, JOINT_SPECS, SCENE_FRAME


def load_replay_inputs(path: str) -> list[tuple[float, object]]:
    """The hand wrenches, springs and joint specs of a recorded session, by receive time [s], in order."""
    from rclpy.serialization import deserialize_message

    from virdas_ros.bag.reader import BagReader

    types = {HAND_WRENCH: HandWrench, HAND_SPRING: HandSpring, JOINT_SPECS: JointSpecArray}
    inputs = sorted(((m.log_time_ns * 1e-9, deserialize_message(m.data, types[m.topic]))
                     for m in BagReader(path).messages(topics=list(types))), key=lambda item: item[0])
    if not inputs:
        raise InputError(f"{path}: no {HAND_SPRING}, {HAND_WRENCH} or {JOINT_SPECS} messages to re-simulate")
    return inputs


def spec_axis(spec) -> np.ndarray | None:
    """A JointSpec's axis (3,) in its parent frame; None when unset (zero)."""
    axis = point_to_array(spec.axis_direction)
    return axis if np.linalg.norm(axis) > 0 else None


def spec_parts(spec) -> list[str]:
    """The parts a JointSpec names (not the world): those an event about it concerns."""
    return [p for p in (spec.parent, spec.child) if p and p != WORLD]


def joint_def_from_msg(spec, parent2world: np.ndarray | None = None) -> JointDef | None:
    """A JointSpec as a scene-frame JointDef, its parent at ``parent2world`` (4, 4) now (None for
    "world"); None for "free" (nothing to realize); PhysicsError for bad geometry."""
    if spec.type == "free":
        return None
    try:
        return joint_in_world(joint_geometry(spec), parent2world)
    except InputError as error:
        raise PhysicsError(str(error)) from None


def joint_from_spec(spec, part_names: Collection[str], part2world: Callable[[str], np.ndarray]) -> JointDef | None:
    """A JointSpec at its parent's pose now (``part2world``) as a JointDef; None for "free"; PhysicsError
    for a type without a realization, an unknown parent or bad geometry."""
    if spec.type == "other":
        raise PhysicsError(f"joint {spec.name!r}: type 'other' has no realization; the parts stay unjoined")
    if spec.parent != WORLD and spec.parent not in part_names:
        raise PhysicsError(f"joint {spec.name!r}: unknown parent part {spec.parent!r}")
    return joint_def_from_msg(spec, None if spec.parent == WORLD else part2world(spec.parent))


def joints_from_specs(specs: Iterable, engine: PhysicsEngine, declared: Mapping[tuple[str, str], Declared]
                      ) -> tuple[list[JointDef], list[tuple[str, list[str]]]]:
    """The joints a JointSpecArray's ``specs`` ask the engine for, and the rejections (text, parts) they bring, in order.

    Each spec is realized at its parent's pose now, with its ranges bounded by the scene's ``declared``
    joint of the pair (a narrowing is noted); one that cannot be realized is left out; one whose range
    contradicts the scene's leaves the joint as the engine holds it (or forms none).
    """
    joints, rejections = [], []
    for spec in specs:
        try:
            joint = joint_from_spec(spec, engine.part_names, engine.part2world)
            if joint is None:
                continue
            joint, note = bounded_joint(joint, declared.get((spec.parent, spec.child)), spec_axis(spec), joint.child2parent)
            if note is not None:
                rejections.append((note, [p for p in (spec.parent, spec.child) if p != WORLD]))
            engine.validate_joint(joint)
            joints.append(joint)
        except RangeConflict as error:
            kept = engine.joints.get(spec.name)
            rejections.append((f"{error}; {'the joint is kept as it was' if kept else 'the joint is not formed'}",
                               spec_parts(spec)))
            if kept is not None:
                joints.append(kept)
        except VirdasError as error:
            rejections.append((str(error), spec_parts(spec)))
    return joints, rejections


def wrench_from_msg(message: HandWrench, part_names: Collection[str]) -> tuple[np.ndarray, np.ndarray]:
    """A hand wrench on the part ``part`` of ``part_names``: (force [N], torque [N m]) at its COM, scene frame;
    InputError for an unknown part, a frame other than the scene's or a non-finite wrench."""
    part = message.part
    if part not in part_names:
        raise InputError(f"hand wrench names unknown part {part!r}")
    if message.header.frame_id not in ("", SCENE_FRAME):
        raise InputError(f"hand wrench on {part!r} is in frame {message.header.frame_id!r}, expected {SCENE_FRAME!r}")
    return wrench_to_arrays(message.wrench, f"hand wrench on {part!r}")


def spring_from_msg(message: HandSpring | DecodedHandSpring, part_names: Collection[str]) -> Spring:
    """A hand spring (a message, or one read from its bytes) on a part of ``part_names`` as the core's checked
    spring; InputError for a bad one."""
    if message.part not in part_names:
        raise InputError(f"hand spring names unknown part {message.part!r}")
    if isinstance(message, DecodedHandSpring):
        v = message.values
        return Spring.validated(message.part, message.sec + message.nanosec * 1e-9, v[0:3], v[3:7], v[7], v[8], v[9],
                                v[10], v[11:14], v[14:17], v[17:20], message.geometric)
    return Spring.validated(
        message.part, time_to_seconds(message.header.stamp), point_to_array(message.target_position),
        quaternion_to_array(message.target_orientation), message.force_stiffness_n_per_m,
        message.torque_stiffness_nm_per_rad, message.force_damping_n_s_per_m,
        message.torque_damping_nm_s_per_rad, point_to_array(message.hand_linear_velocity),
        point_to_array(message.hand_angular_velocity), point_to_array(message.carried_force), message.geometric)


def states_cdr(stamp: Time, outputs: PartOutputs, held: Collection[str]) -> bytes:
    """Every part's state from the engine's batched outputs, serialized (``ros/cdr.py``: a
    fraction of the cost of building and serializing rclpy objects); ``held``: the parts the hand holds."""
    return _states_encoder(outputs.names).encode(stamp.sec, stamp.nanosec, outputs, held)


@functools.lru_cache(maxsize=8)
def _states_encoder(names: tuple[str, ...]) -> PartStatesEncoder:
    return PartStatesEncoder(names, SCENE_FRAME)


def contact_message(records, stamp: Time) -> ContactConstraintArray:
    message = ContactConstraintArray()
    message.header.stamp, message.header.frame_id = stamp, SCENE_FRAME
    for r in records:
        message.contacts.append(ContactConstraint(
            id=r.id, master=r.master, slave=r.slave, type=r.type, position=array_to_point(r.position_m),
            edge_master=array_to_vector3(r.edge_master), edge_slave=array_to_vector3(r.edge_slave),
            normal=array_to_vector3(r.normal), restitution=float(r.restitution), friction_model=r.friction_model,
            friction_coefficient=float(min(r.friction_coefficient, 1e300)), penetration_m=float(r.penetration_m),
            normal_force_n=float(r.normal_force_n)))
    return message


def markers_message(stamp: Time, parts: Iterable[LoadedPart], mesh_uris: Mapping[str, str], outputs: PartOutputs,
                    engine: PhysicsEngine, contact_records, drag_lines_m: Iterable[tuple[np.ndarray, np.ndarray]]
                    ) -> MarkerArray:
    """The scene for RViz: part meshes, the engine's joint axes, contact points and the hand's drag springs
    (``drag_lines_m``: (start, end) [m] each)."""
    markers = MarkerArray()
    lifetime = Duration(sec=1)

    def marker(namespace: str, marker_id: int, kind: int, rgba) -> Marker:
        m = Marker(ns=namespace, id=marker_id, type=kind, action=Marker.ADD, lifetime=lifetime)
        m.header.stamp, m.header.frame_id = stamp, SCENE_FRAME
        m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
        m.pose.orientation.w = 1.0
        return m

    frames = {name: (position, quaternion) for name, position, quaternion
              in zip(outputs.names, outputs.part_positions_m, outputs.quaternions_xyzw)}
    for index, part in enumerate(parts):
        m = marker("parts", index, Marker.MESH_RESOURCE, part.spec.color_rgba)
        m.pose = arrays_to_pose(*frames[part.name])
        m.mesh_resource = mesh_uris[part.name]
        m.scale.x = m.scale.y = m.scale.z = float(part.spec.mesh_scale)
        markers.markers.append(m)
    for index, joint in enumerate(engine.joints.values()):
        direction = joint.axis_direction if joint.axis_direction is not None else joint.plane_normal
        origin = next((v for v in (joint.axis_point_m, joint.center_m, joint.plane_point_m) if v is not None),
                      engine.com2world(joint.child)[:3, 3])
        m = marker("joints", index, Marker.ARROW if direction is not None else Marker.SPHERE, (0.1, 0.9, 0.2, 1.0))
        if direction is not None:
            m.points = [array_to_point(origin), array_to_point(origin + 0.05 * direction)]
            m.scale.x, m.scale.y, m.scale.z = 0.002, 0.004, 0.006
        else:
            m.pose.position = array_to_point(origin)
            m.scale.x = m.scale.y = m.scale.z = 0.006
        markers.markers.append(m)
    contacts = marker("contacts", 0, Marker.SPHERE_LIST, (1.0, 0.2, 0.2, 1.0))
    contacts.points = [array_to_point(r.position_m) for r in contact_records]
    contacts.scale.x = contacts.scale.y = contacts.scale.z = 0.002
    contacts.action = Marker.ADD if contacts.points else Marker.DELETE
    markers.markers.append(contacts)
    spring = marker("drag_spring", 0, Marker.LINE_LIST, (1.0, 0.8, 0.1, 1.0))
    spring.scale.x = 0.001
    for start_m, end_m in drag_lines_m:
        spring.points += [array_to_point(start_m), array_to_point(end_m)]
    spring.action = Marker.ADD if spring.points else Marker.DELETE
    markers.markers.append(spring)
    return markers


def event_message(stamp: Time, kind: int, source: str, text: str, parts: list[str],
                  value: float = math.nan) -> AssemblyEvent:
    event = AssemblyEvent(kind=kind, source=source, parts=parts, value=float(value), message=text)
    event.header.stamp, event.header.frame_id = stamp, SCENE_FRAME
    return event
