"""Joint ranges of a live session: the scene's declared ranges and the relations' limits, merged, never widened.

A scene declares joints (``joints:``, docs/scene-format.md) with ranges measured from the
scene's own configuration (the parts' poses in the file). The constraint manager derives
joints from relations, whose ``limits`` (and its published JointSpec ranges) are measured from
the analysed configuration, the child pose at which the joint was derived.
``declared_in_spec_zero`` moves a declared range into that zero and flips it when the derived
axis points the other way; ``merged`` intersects it with the relations' limits; ``guard_ranges``
is the physics node's check of a JointSpec against the scene. A range never comes out wider than the scene declares; one that
does not overlap the declared range raises RangeConflict, whose message says which and why.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import ConstraintError, InputError, SceneError
from virdas_ros.core.joint_motion import AXIAL_COORDINATE_TYPES, ROTATION_COORDINATE_TYPES, WORLD, JointDef
from virdas_ros.core.scene import parse_joint

Range = tuple[float, float]
UNLIMITED: Range = (-math.inf, math.inf)
# Axes closer than this to parallel are the same axis (a declared range applies to the derived joint), rad.
PARALLEL_TOLERANCE_RAD = 1e-3
# Ranges equal within this are the same (JointSpec values travel as float64) [m or rad].
RANGE_TOLERANCE = 1e-9


class RangeConflict(ConstraintError):
    """A range that does not overlap the range the scene declares for the same joint coordinate."""


@dataclass(frozen=True)
class JointRanges:
    """Ranges of one joint: (lower, upper) [rad] about / [m] along its axis; -inf/+inf unbounded."""

    rotation_rad: Range = UNLIMITED
    translation_m: Range = UNLIMITED


@dataclass(frozen=True)
class Declared:
    """A joint the scene declares for a part pair, with the pair's scene configuration.

    ``child2parent`` (4, 4): the child part frame in the parent part frame in the scene file
    (the zero of the declared ranges). ``axis_parent`` (3,): the joint axis in the parent frame
    (None for joints without one); ``axis_point_parent`` (3,) [m] a point on it.
    """

    joint: JointDef
    child2parent: np.ndarray
    axis_parent: np.ndarray | None
    axis_point_parent: np.ndarray | None


def declared_joints(joints: Iterable[JointDef], part2scene: Mapping[str, np.ndarray]) -> dict[tuple[str, str], Declared]:
    """The scene's joints by (parent, child), with their zero configuration from ``part2scene`` ((4, 4) [m])."""
    out: dict[tuple[str, str], Declared] = {}
    for joint in joints:
        parent2scene = np.eye(4) if joint.parent == WORLD else np.asarray(part2scene[joint.parent], float)
        child2scene = np.asarray(part2scene[joint.child], float)
        scene2parent = np.linalg.inv(parent2scene)
        axis = point = None
        if joint.axis_direction is not None:
            axis = scene2parent[:3, :3] @ joint.axis_direction
            point = scene2parent[:3, :3] @ joint.axis_point_m + scene2parent[:3, 3]
        out[(joint.parent, joint.child)] = Declared(joint, scene2parent @ child2scene, axis, point)
    return out


def parse_declared_joints(raw: object, part_names: Iterable[str], source: str) -> tuple[list[JointDef], list[str]]:
    """The ``joints:`` section of a scene file, one joint at a time: (good joints, one line per rejected one)."""
    if raw is None:
        return [], []
    if not isinstance(raw, list):
        return [], [f"{source}: 'joints' must be a list; no declared joint ranges apply"]
    names = set(part_names)
    good, rejected = [], []
    for index, body in enumerate(raw):
        try:
            good.append(parse_joint(body, index, names))
        except (SceneError, InputError) as error:
            rejected.append(f"{source}: {error}; its ranges do not apply")
    return good, rejected


def coordinates(declared: Declared, child2parent: np.ndarray) -> tuple[float, float]:
    """(rotation [rad] about, translation [m] along) the declared axis from its zero to ``child2parent`` (4, 4)."""
    if declared.axis_parent is None:
        return 0.0, 0.0
    motion = np.asarray(child2parent, float) @ np.linalg.inv(declared.child2parent)  # zero pose to this one, parent frame
    rotation = motion[:3, :3]
    # The twist of the rotation about the axis (swing-twist split of its quaternion), in (-pi, pi].
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    angle = _wrapped(2.0 * math.atan2(float(declared.axis_parent @ np.array([x, y, z])), float(w)))
    moved_point = rotation @ declared.axis_point_parent + motion[:3, 3]
    return angle, float(declared.axis_parent @ (moved_point - declared.axis_point_parent))


def _wrapped(angle_rad: float) -> float:
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


def declared_in_spec_zero(declared: Declared, joint_type: str, axis_parent: np.ndarray | None,
                          child2parent: np.ndarray) -> JointRanges:
    """The declared ranges measured from ``child2parent`` and about/along ``axis_parent`` (a derived joint's).

    A coordinate the derived joint does not share with the declared one (another axis, a type
    without it) is unlimited: the declared range bounds a motion the joint does not have.
    """
    joint = declared.joint
    if declared.axis_parent is None or axis_parent is None:
        return JointRanges()
    axis = np.asarray(axis_parent, float) / np.linalg.norm(axis_parent)
    cosine = float(axis @ declared.axis_parent)
    if abs(cosine) < math.cos(PARALLEL_TOLERANCE_RAD):
        return JointRanges()
    sign = 1.0 if cosine > 0 else -1.0
    angle_rad, along_m = coordinates(declared, child2parent)

    def moved(bounds: Range | None, offset: float, applies: bool) -> Range:
        if bounds is None or not applies:
            return UNLIMITED
        low, high = bounds[0] - offset, bounds[1] - offset
        return (low, high) if sign > 0 else (-high, -low)

    rotation = moved(joint.rotation_range_rad, angle_rad,
                     joint.type in ROTATION_COORDINATE_TYPES and joint_type in ROTATION_COORDINATE_TYPES)
    translation = moved(joint.translation_range_m, along_m,
                        joint.type in AXIAL_COORDINATE_TYPES and joint_type in AXIAL_COORDINATE_TYPES)
    return JointRanges(rotation, translation)


def intersect(declared: Range, given: Range, what: str) -> Range:
    """``given`` narrowed to ``declared``; RangeConflict when they do not overlap (``what`` names the coordinate)."""
    low, high = max(declared[0], given[0]), min(declared[1], given[1])
    if low > high + RANGE_TOLERANCE:
        raise RangeConflict(f"{what} range {_show(given, what)} does not overlap the scene's {_show(declared, what)}")
    return (low, max(low, high))


def widens(declared: Range, given: Range) -> bool:
    """True when ``given`` reaches beyond ``declared`` on either side."""
    return given[0] < declared[0] - RANGE_TOLERANCE or given[1] > declared[1] + RANGE_TOLERANCE


def merged(declared: JointRanges, given: JointRanges, name: str) -> JointRanges:
    """Both coordinates of ``given`` narrowed to ``declared``; RangeConflict naming the joint ``name``."""
    try:
        return JointRanges(intersect(declared.rotation_rad, given.rotation_rad, "rotation"),
                           intersect(declared.translation_m, given.translation_m, "translation"))
    except RangeConflict as error:
        raise RangeConflict(f"joint {name!r}: {error}") from None


def _show(bounds: Range, what: str) -> str:
    if what == "rotation":
        return "[" + ", ".join(f"{math.degrees(b):.4g}" for b in bounds) + "] deg"
    return "[" + ", ".join(f"{b * 1000.0:.4g}" for b in bounds) + "] mm"


def describe(ranges: JointRanges) -> str:
    """One readable line: rotation in degrees, translation in millimetres."""
    return f"rotation {_show(ranges.rotation_rad, 'rotation')}, translation {_show(ranges.translation_m, 'translation')}"


def relation_ranges(rotation_rad: Sequence[float] | None, translation_m: Sequence[float] | None) -> JointRanges:
    """JointRanges from a relation's optional limits (None: unbounded)."""
    return JointRanges(_float_pair(rotation_rad) if rotation_rad is not None else UNLIMITED,
                       _float_pair(translation_m) if translation_m is not None else UNLIMITED)


def _float_pair(values: Sequence[float]) -> Range:
    low, high = values
    return (float(low), float(high))


@dataclass(frozen=True)
class GuardResult:
    """What the physics takes of a JointSpec's ranges: ``ranges``, and ``note`` when it is not what was sent."""

    ranges: JointRanges
    note: str | None = None


def guard_ranges(declared: Declared | None, joint_type: str, axis_parent: np.ndarray | None,
                 child2parent: np.ndarray | None, sent: JointRanges, name: str) -> GuardResult:
    """The ranges a physics engine may apply for a JointSpec: never wider than the scene declares.

    ``axis_parent`` (3,) and ``child2parent`` (4, 4) are the spec's axis and configuration in its
    parent frame (the zero of ``sent``). A range wider than the declared one is narrowed to it
    (the note says so); one that does not overlap it raises RangeConflict.
    """
    if declared is None:
        return GuardResult(sent)
    zero = declared.child2parent if child2parent is None else child2parent
    bound = declared_in_spec_zero(declared, joint_type, axis_parent, zero)
    ranges = merged(bound, sent, name)
    if widens(bound.rotation_rad, sent.rotation_rad) or widens(bound.translation_m, sent.translation_m):
        return GuardResult(ranges, f"joint {name!r}: the spec's {describe(sent)} is wider than the scene declares; "
                                   f"applying {describe(ranges)}")
    return GuardResult(ranges)


def bounded_joint(joint: JointDef, declared: Declared | None, axis_parent: np.ndarray | None,
                  child2parent: np.ndarray | None) -> tuple[JointDef, str | None]:
    """``joint`` (from a JointSpec) with its ranges bounded by the scene's ``declared`` joint of its pair
    (``guard_ranges``), and the note saying when they were narrowed; RangeConflict when they do not overlap.

    ``axis_parent`` and ``child2parent`` are the spec's, in its parent frame. An unlimited range is None.
    """
    sent = JointRanges(joint.rotation_range_rad or UNLIMITED, joint.translation_range_m or UNLIMITED)
    guard = guard_ranges(declared, joint.type, axis_parent, child2parent, sent, joint.name)
    if guard.ranges == sent:
        return joint, guard.note

    def bounded(bounds: Range) -> Range | None:
        return None if bounds == UNLIMITED else bounds
    return replace(joint, rotation_range_rad=bounded(guard.ranges.rotation_rad),
                   translation_range_m=bounded(guard.ranges.translation_m)), guard.note
