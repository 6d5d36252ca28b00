"""What the hand grasps and how the grasped part may move: nearest part in reach and joint free motion at the COM."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import as_unit_quaternion, as_vector3, null_space, row_span
from virdas_ros.core.joint_motion import WORLD, JointGeometry, anchor_frame_world, free_twist_basis, joint_in_world
from virdas_ros.core.stiffness import FreeMotion

FREE_JOINT_TYPE = "free"
"""A JointSpec of this type leaves the part free: it neither constrains nor restricts it."""
UNKNOWN_JOINT_TYPE = "other"
"""A motion space that is none of Table 1: the part is constrained, its free motion unknown."""
BASIS_TOLERANCE = 1e-9
"""Singular values below this (relative to max(1, largest)) count as zero when a span is computed."""


# -- grasp selection --------------------------------------------------------------------------


@dataclass(frozen=True)
class GraspCandidate:
    """A part the hand might grasp: its name, centre of mass ``com_world_m`` (3,) [m], and whether it is fixed."""

    name: str
    com_world_m: np.ndarray
    fixed: bool = False


@dataclass(frozen=True)
class GraspChoice:
    """Outcome of :func:`select_grasp_part`; ``part_name`` None means nothing was in reach (not an error).

    ``distance_m``: hand to the chosen COM (NaN without a choice); ``nearest_name`` and
    ``nearest_distance_m``: the nearest movable part whatever the radius (None / inf without any).
    """

    part_name: str | None
    distance_m: float
    nearest_name: str | None
    nearest_distance_m: float

    @property
    def success(self) -> bool:
        return self.part_name is not None

    def refusal(self, hand_position_m: np.ndarray, radius_m: float) -> str:
        """Why a grasp at ``hand_position_m`` took nothing: no part within ``radius_m``, and the nearest."""
        nearest = (f"nearest movable part {self.nearest_name!r} is {self.nearest_distance_m:.3f} m away"
                   if self.nearest_name else "no movable part state received yet")
        return (f"grasp at hand position {np.round(hand_position_m, 4).tolist()} m ignored: no part within "
                f"{radius_m:g} m ({nearest})")


def select_grasp_part(hand_position_m: object, candidates: Iterable[GraspCandidate], radius_m: float) -> GraspChoice:
    """The movable part whose COM is nearest the hand position (3,) [m], if within ``radius_m`` [m].

    Fixed parts are never chosen. Ties go to the alphabetically first name, so the choice
    does not depend on message order.
    """
    hand = as_vector3(hand_position_m, "hand_position_m")
    radius = float(radius_m)
    if not (math.isfinite(radius) and radius > 0.0):
        raise InputError(f"radius_m must be finite and > 0, got {radius_m!r}")
    best: tuple[float, str] | None = None
    for candidate in candidates:
        if candidate.fixed:
            continue
        distance = float(np.linalg.norm(as_vector3(candidate.com_world_m, f"part {candidate.name!r} com") - hand))
        if best is None or (distance, candidate.name) < best:
            best = (distance, candidate.name)
    if best is None:
        return GraspChoice(None, math.nan, None, math.inf)
    distance, name = best
    if distance <= radius:
        return GraspChoice(name, distance, name, distance)
    return GraspChoice(None, math.nan, name, distance)


# -- joints and free motion -------------------------------------------------------------------


def _pose_matrix(joint: JointGeometry, pose: tuple[object, object]) -> np.ndarray:
    """(position (3,) m, quat xyzw) of ``joint``'s parent as a (4, 4) transform; InputError for a bad one."""
    parent2world = np.eye(4)
    parent2world[:3, :3] = Rotation.from_quat(as_unit_quaternion(pose[1], f"joint {joint.name!r} parent")).as_matrix()
    parent2world[:3, 3] = as_vector3(pose[0], f"joint {joint.name!r} parent position")
    return parent2world


def is_constrained_by_joints(part_name: str, joints: Iterable[JointGeometry]) -> bool:
    """True when the part is the parent or child of any joint whose type is not "free"."""
    return any(joint.involves(part_name) and joint.type != FREE_JOINT_TYPE for joint in joints)


@dataclass(frozen=True)
class PartMotion:
    """How the grasped part may move: ``constrained`` (constrained space), ``free_motion`` (None = unrestricted or unknown).

    ``warnings``: joints whose geometry could not be used, one line each.
    """

    constrained: bool
    free_motion: FreeMotion | None
    warnings: tuple[str, ...] = ()


def part_motion(
    part_name: str,
    com_world_m: object,
    joints: Iterable[JointGeometry],
    part_poses: Mapping[str, tuple[object, object]],
    grounded: Iterable[str] = (),
    in_contact: bool = False,
) -> PartMotion:
    """Constrained space and the free motion (world frame, at the COM ``com_world_m`` (3,) m) of a part.

    ``part_poses``: part frame to world (position (3,) m, quat xyzw) of the joints' parents;
    ``grounded``: fixed part names ("world" always is); ``in_contact``: PartState.constrained.

    Only joints to the ground or to a fixed part restrict the free motion: a joint to a
    movable part lets that part come along. Their free twists (Table 1) are moved to the
    COM and intersected; the translation basis spans the COM velocities of the free twists
    (a hinge lets the COM move on its circle) and the rotation basis their angular
    velocities. ``free_motion`` is None when no joint restricts the part, when a
    restricting joint is of type "other", or when its geometry is unusable (see warnings).
    """
    com = as_vector3(com_world_m, "com_world_m")
    grounded_names = set(grounded) | {WORLD}
    joints = list(joints)
    constrained = bool(in_contact) or is_constrained_by_joints(part_name, joints)
    complements: list[np.ndarray] = []
    warnings: list[str] = []
    unknown = False
    for joint in joints:
        if not joint.involves(part_name) or joint.type == FREE_JOINT_TYPE:
            continue
        if joint.other(part_name) not in grounded_names:
            continue
        if joint.type == UNKNOWN_JOINT_TYPE:
            unknown = True
            continue
        try:
            parent_pose = None if joint.parent == WORLD else part_poses.get(joint.parent)
            if joint.parent != WORLD and parent_pose is None:
                raise InputError(f"joint {joint.name!r}: no pose known for parent {joint.parent!r}")
            definition = joint_in_world(joint, None if parent_pose is None else _pose_matrix(joint, parent_pose))
            anchor2world = anchor_frame_world(definition, com)
            twists = free_twist_basis(definition.type, anchor2world)  # (6, k): (omega, v at the anchor)
        except InputError as error:
            warnings.append(str(error))
            unknown = True
            continue
        lever = com - anchor2world[:3, 3]
        at_com = twists.copy()
        if twists.size:
            at_com[3:] = twists[3:] + np.cross(twists[:3].T, lever).T
        rows = row_span(at_com.T, BASIS_TOLERANCE)
        complements.append(np.eye(6) - rows.T @ rows)
    if unknown or not complements:
        return PartMotion(constrained, None, tuple(warnings))
    free_twists = null_space(np.vstack(complements), BASIS_TOLERANCE)  # (k, 6) at the COM
    return PartMotion(constrained, FreeMotion(translation_basis_world=row_span(free_twists[:, 3:], BASIS_TOLERANCE),
                                              rotation_basis_world=row_span(free_twists[:, :3], BASIS_TOLERANCE)),
                      tuple(warnings))


@dataclass(frozen=True)
class PartSample:
    """The latest valid state of a part: part frame (position (3,) m, quat xyzw), COM (3,) m, twist (6,) (omega, v), flags.

    ``in_contact``: PartState.constrained (held by contacts); ``stamp``: of the message it came in (opaque here).
    """

    position_m: np.ndarray
    quat_xyzw: np.ndarray
    com_m: np.ndarray
    twist: np.ndarray
    fixed: bool
    in_contact: bool
    stamp: object = None


def nearest_part(hand_position_m: object, samples: Mapping[str, PartSample], fixed_parts: Iterable[str],
                 radius_m: float) -> GraspChoice:
    """:func:`select_grasp_part` among the sampled parts; those fixed by the scene (``fixed_parts``) or their state never are."""
    fixed = set(fixed_parts)
    candidates = [GraspCandidate(name, s.com_m, s.fixed or name in fixed) for name, s in samples.items()]
    return select_grasp_part(hand_position_m, candidates, radius_m)


def sampled_part_motion(part_name: str, samples: Mapping[str, PartSample], joints: Iterable[JointGeometry],
                        fixed_parts: Iterable[str]) -> PartMotion:
    """:func:`part_motion` of a sampled part, the joints' parents posed and grounded by their samples and the scene."""
    sample = samples[part_name]
    grounded = set(fixed_parts) | {name for name, s in samples.items() if s.fixed}
    poses = {name: (s.position_m, s.quat_xyzw) for name, s in samples.items()}
    return part_motion(part_name, sample.com_m, joints, poses, grounded, sample.in_contact)

