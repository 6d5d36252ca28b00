"""Joints of Table 1 as geometry: anchor frames, constraint rows and errors, free-motion twist bases.

Conventions. A joint joins a parent (a part, or "world") and a child. When the joint forms,
one *anchor frame* is placed in the scene (``anchor_frame_world``) and attached twice: rigidly
to the parent (``parent_anchor2world``) and rigidly to the child (``child_anchor2world``). The
two copies coincide at formation, so every joint coordinate (translation along the axis,
rotation about it, in-plane distance) is 0 there, and ranges are measured from that pose
(the DOF analysis measures its limits from the analysed configuration in the same way).

Anchor axes: ``z`` is the joint axis (revolute, prismatic, cylindrical) or the plane normal
(planar, cylinder_plane, sphere_plane); for cylinder_plane ``x`` is the cylinder axis.

Twists are 6-vectors ``(omega, v)`` in the scene frame: angular velocity [rad/s] and the
velocity [m/s] of the material point at the child anchor's origin. Constraint *rows* (m, 6)
act on the relative twist of the child w.r.t. the parent (the parent's material point at the
same place) and the *errors* (m,) are the matching position-level violations [m or rad],
so that ``d(errors)/dt = rows @ relative_twist`` to first order.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import null_space

WORLD = "world"
REALIZABLE_JOINT_TYPES: tuple[str, ...] = (
    "fixed", "revolute", "prismatic", "cylindrical", "spherical", "planar", "cylinder_plane", "sphere_plane",
)
# Joint types that carry a rotation coordinate about anchor z (or anchor x for cylinder_plane).
ROTATION_COORDINATE_TYPES = frozenset({"revolute", "cylindrical", "cylinder_plane"})
# Joint types that carry a translation coordinate along anchor z.
AXIAL_COORDINATE_TYPES = frozenset({"prismatic", "cylindrical"})
# Joint types whose translation range bounds the in-plane distance from the formation point.
PLANE_COORDINATE_TYPES = frozenset({"planar", "cylinder_plane", "sphere_plane"})
# Degrees of freedom of each type.
JOINT_DOF: dict[str, int] = {
    "fixed": 0, "revolute": 1, "prismatic": 1, "cylindrical": 2, "spherical": 3,
    "planar": 3, "cylinder_plane": 4, "sphere_plane": 5,
}
# An axis and a plane normal closer than this to perpendicular are accepted (cylinder_plane), rad.
PERPENDICULAR_TOLERANCE_RAD = 1e-3


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of 3-vectors, (3,) x (3,) or row-wise (m, 3) x (3,) / (m, 3); faster than np.cross for small arrays."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1 and b.ndim == 1:
        return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    a2, b2 = np.atleast_2d(a), np.atleast_2d(b)
    out = np.empty((max(len(a2), len(b2)), 3))
    out[:, 0] = a2[:, 1] * b2[:, 2] - a2[:, 2] * b2[:, 1]
    out[:, 1] = a2[:, 2] * b2[:, 0] - a2[:, 0] * b2[:, 2]
    out[:, 2] = a2[:, 0] * b2[:, 1] - a2[:, 1] * b2[:, 0]
    return out


def _vector3(value, what: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise InputError(f"{what}: expected 3 finite numbers, got {np.asarray(value).tolist()!r}")
    return array


def _unit3(value, what: str) -> np.ndarray:
    array = _vector3(value, what)
    norm = float(np.linalg.norm(array))
    if norm < 1e-12:
        raise InputError(f"{what}: expected a non-zero direction, got {array.tolist()}")
    return array / norm


def _range(value, what: str) -> tuple[float, float] | None:
    """``None`` (unlimited) or a (lower, upper) pair; -inf/+inf bound nothing on that side.

    Both bounds infinite, or lower >= upper, mean unlimited: that is how a range says "no limit"
    in URDF-style specs (lower > upper) and in a JointSpec message left at its default (0, 0).
    NaN is an error.
    """
    if value is None:
        return None
    low, high = (float(v) for v in value)
    if np.isnan(low) or np.isnan(high):
        raise InputError(f"{what}: expected [lower, upper] without NaN, got {[low, high]}")
    if low >= high or (np.isinf(low) and np.isinf(high)):
        return None
    return (low, high)


@dataclass(frozen=True)
class JointDef:
    """A joint to realize, in the scene frame (metres, unit directions, radians).

    Only the fields its type needs are used: ``axis_point_m``/``axis_direction`` (revolute,
    prismatic, cylindrical, cylinder_plane), ``plane_point_m``/``plane_normal`` (planar,
    cylinder_plane, sphere_plane), ``center_m`` (spherical, sphere_plane). Ranges are
    (lower, upper) or None for unlimited; see the module docstring for their zero.
    """

    name: str
    type: str
    parent: str
    child: str
    axis_point_m: np.ndarray | None = None
    axis_direction: np.ndarray | None = None
    plane_point_m: np.ndarray | None = None
    plane_normal: np.ndarray | None = None
    center_m: np.ndarray | None = None
    translation_range_m: tuple[float, float] | None = None
    rotation_range_rad: tuple[float, float] | None = None
    child2parent: np.ndarray | None = None
    """(4, 4) child part frame in the parent part frame that the DOF analysis found to satisfy the
    constraints exactly; the engine forms the joint there when that is a small snap (None: where
    the child is)."""

    @staticmethod
    def make(name: str, type: object, parent: str, child: str, *, axis_point_m=None, axis_direction=None,
             plane_point_m=None, plane_normal=None, center_m=None, translation_range_m=None,
             rotation_range_rad=None) -> JointDef:
        """Build a checked JointDef; raise InputError naming the joint and the bad field."""
        what = f"joint {name!r}"
        if not isinstance(name, str) or not name:
            raise InputError(f"joint: expected a non-empty name, got {name!r}")
        if not isinstance(type, str) or type not in REALIZABLE_JOINT_TYPES:
            raise InputError(f"{what}: type {type!r} cannot be realized; expected one of {', '.join(REALIZABLE_JOINT_TYPES)}")
        if not parent or not child:
            raise InputError(f"{what}: parent and child must be named, got {parent!r}, {child!r}")
        if parent == child:
            raise InputError(f"{what}: parent and child are the same part {child!r}")
        if child == WORLD:
            raise InputError(f"{what}: the child cannot be {WORLD!r}")
        needs_axis = type in ("revolute", "prismatic", "cylindrical", "cylinder_plane")
        needs_plane = type in ("planar", "cylinder_plane", "sphere_plane")
        needs_center = type in ("spherical", "sphere_plane")

        def need(value, label: str, unit: bool) -> np.ndarray:
            if value is None:
                raise InputError(f"{what}: a {type} joint needs {label}")
            return _unit3(value, f"{what} {label}") if unit else _vector3(value, f"{what} {label}")

        axis_point = need(axis_point_m, "axis_point", False) if needs_axis else None
        axis_dir = need(axis_direction, "axis_direction", True) if needs_axis else None
        normal = need(plane_normal, "plane_normal", True) if needs_plane else None
        if needs_plane:
            fallback = axis_point if axis_point is not None else center_m
            plane_point = need(plane_point_m if plane_point_m is not None else fallback, "plane_point", False)
        else:
            plane_point = None
        center = need(center_m, "center", False) if needs_center else None
        if type == "cylinder_plane":
            if axis_dir is None or normal is None:  # needs_axis and needs_plane hold for it
                raise InputError(f"{what}: a cylinder_plane joint needs axis_direction and plane_normal")
            cosine = abs(float(axis_dir @ normal))
            if cosine > np.sin(PERPENDICULAR_TOLERANCE_RAD):
                raise InputError(f"{what}: the cylinder axis must lie parallel to the plane "
                                 f"(axis . normal = {cosine:.3g})")
            axis_dir = axis_dir - (axis_dir @ normal) * normal
            axis_dir /= np.linalg.norm(axis_dir)
        return JointDef(
            name, type, parent, child, axis_point, axis_dir, plane_point, normal, center,
            _range(translation_range_m, f"{what} translation range"),
            _range(rotation_range_rad, f"{what} rotation range"),
        )


def perpendicular_basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) completing the unit ``direction`` (3,) to a right-handed frame."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x_axis = cross3(helper, direction)
    x_axis /= np.linalg.norm(x_axis)
    return x_axis, cross3(direction, x_axis)


def _frame(origin_m: np.ndarray, z_axis: np.ndarray | None, x_hint: np.ndarray | None = None) -> np.ndarray:
    anchor2world = np.eye(4)
    anchor2world[:3, 3] = origin_m
    if z_axis is not None:
        if x_hint is None:
            x_axis, y_axis = perpendicular_basis(z_axis)
        else:
            x_axis = x_hint - (x_hint @ z_axis) * z_axis
            x_axis /= np.linalg.norm(x_axis)
            y_axis = cross3(z_axis, x_axis)
        anchor2world[:3, :3] = np.column_stack([x_axis, y_axis, z_axis])
    return anchor2world


def _center_of(joint: JointDef) -> np.ndarray:
    if joint.center_m is None:
        raise InputError(f"joint {joint.name!r}: a {joint.type} joint needs center")
    return joint.center_m


@dataclass(frozen=True)
class JointGeometry:
    """A joint as a JointSpec gives it: geometry in the PARENT part's frame (the scene frame for "world").

    Points in metres, directions unit (zero where the type has none). Ranges (lower, upper) as
    :meth:`JointDef.make` takes them (lower >= upper: unlimited); ``child2parent`` (4, 4) or None.
    """

    name: str
    type: str
    parent: str
    child: str
    axis_point_parent_m: np.ndarray
    axis_direction_parent: np.ndarray
    plane_point_parent_m: np.ndarray
    plane_normal_parent: np.ndarray
    center_parent_m: np.ndarray
    translation_range_m: tuple[float, float] = (0.0, 0.0)
    rotation_range_rad: tuple[float, float] = (0.0, 0.0)
    child2parent: np.ndarray | None = None

    def involves(self, part_name: str) -> bool:
        return part_name in (self.parent, self.child)

    def other(self, part_name: str) -> str:
        return self.parent if part_name == self.child else self.child


def joint_in_world(joint: JointGeometry, parent2world: np.ndarray | None) -> JointDef:
    """The joint as a checked :class:`JointDef` in the scene frame, its parent at ``parent2world``
    (4, 4) now (None for "world"); InputError naming the joint and the bad field."""
    rotation = np.eye(3) if parent2world is None else np.asarray(parent2world, dtype=float)[:3, :3]
    origin = np.zeros(3) if parent2world is None else np.asarray(parent2world, dtype=float)[:3, 3]

    def point(value: np.ndarray) -> np.ndarray:
        return rotation @ np.asarray(value, dtype=float) + origin

    def direction(value: np.ndarray) -> np.ndarray | None:
        vector = np.asarray(value, dtype=float)
        return rotation @ vector if float(np.linalg.norm(vector)) > 0.0 else None

    definition = JointDef.make(
        joint.name, joint.type, joint.parent, joint.child,
        axis_point_m=point(joint.axis_point_parent_m), axis_direction=direction(joint.axis_direction_parent),
        plane_point_m=point(joint.plane_point_parent_m), plane_normal=direction(joint.plane_normal_parent),
        center_m=point(joint.center_parent_m),
        translation_range_m=joint.translation_range_m, rotation_range_rad=joint.rotation_range_rad)
    return definition if joint.child2parent is None else dataclasses.replace(definition, child2parent=joint.child2parent)


def anchor_frame_world(joint: JointDef, child_com_world_m: np.ndarray) -> np.ndarray:
    """The joint's anchor frame (4, 4) in the scene frame at formation.

    Origin: on the axis or plane, at the foot of the child's centre of mass
    ``child_com_world_m`` (3,) [m] (fixed: the COM itself; spherical and sphere_plane: the centre).
    """
    com = np.asarray(child_com_world_m, dtype=float)
    if joint.type == "fixed":
        return _frame(com, None)
    if joint.type == "spherical":
        return _frame(_center_of(joint), None)
    if joint.type in ("revolute", "prismatic", "cylindrical"):
        axis = joint.axis_direction
        foot = joint.axis_point_m + ((com - joint.axis_point_m) @ axis) * axis
        return _frame(foot, axis)
    if joint.type == "planar":
        normal = joint.plane_normal
        foot = com - ((com - joint.plane_point_m) @ normal) * normal
        return _frame(foot, normal)
    if joint.type == "cylinder_plane":
        axis = joint.axis_direction
        foot = joint.axis_point_m + ((com - joint.axis_point_m) @ axis) * axis
        return _frame(foot, joint.plane_normal, x_hint=axis)
    if joint.type == "sphere_plane":
        return _frame(_center_of(joint), joint.plane_normal)
    raise InputError(f"joint {joint.name!r}: type {joint.type!r} has no anchor frame")


def rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [rad] of a rotation matrix (3, 3) (axis times angle, angle in [0, pi])."""
    cosine = np.clip((np.trace(rotation) - 1.0) * 0.5, -1.0, 1.0)
    angle = float(np.arccos(cosine))
    skew = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    if angle < 1e-6:
        return 0.5 * skew
    if np.pi - angle < 1e-4:
        # near pi: the axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(rotation) + 1.0) * 0.5, 0.0))
        index = int(np.argmax(axis))
        signs = np.sign(rotation[index] + rotation[:, index])
        signs[index] = 1.0
        axis = axis * np.where(signs == 0, 1.0, signs)
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * np.sin(angle)) * skew


def quaternion_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (4,) xyzw of a rotation matrix (3, 3) (Shepperd's method, w >= 0)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s])
    if q[3] < 0:
        q = -q
    return q / np.linalg.norm(q)


def rotation_matrix(rotation_vector_rad: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a rotation vector (3,) [rad] (Rodrigues)."""
    angle = float(np.linalg.norm(rotation_vector_rad))
    if angle < 1e-12:
        return np.eye(3)
    k = rotation_vector_rad / angle
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * skew + (1.0 - np.cos(angle)) * (skew @ skew)


def joint_coordinates(joint_type: str, parent_anchor2world: np.ndarray, child_anchor2world: np.ndarray) -> dict[str, float]:
    """Joint coordinates measured from formation: ``translation_m`` along z (axial types),
    ``rotation_rad`` about z (x for cylinder_plane), ``plane_distance_m`` in the plane (plane types)."""
    rotation_p = parent_anchor2world[:3, :3]
    rotation_c = child_anchor2world[:3, :3]
    offset_world = child_anchor2world[:3, 3] - parent_anchor2world[:3, 3]
    offset_anchor = rotation_p.T @ offset_world
    coordinates: dict[str, float] = {}
    if joint_type in AXIAL_COORDINATE_TYPES:
        coordinates["translation_m"] = float(offset_anchor[2])
    if joint_type in PLANE_COORDINATE_TYPES:
        coordinates["plane_distance_m"] = float(np.hypot(offset_anchor[0], offset_anchor[1]))
    if joint_type in ("revolute", "cylindrical"):
        x_c = rotation_p.T @ rotation_c[:, 0]
        coordinates["rotation_rad"] = float(np.arctan2(x_c[1], x_c[0]))
    elif joint_type == "cylinder_plane":
        # rotation of the child about its own cylinder axis (its x): the parent's z seen from the child
        z_p_in_c = rotation_c.T @ rotation_p[:, 2]
        coordinates["rotation_rad"] = float(np.arctan2(z_p_in_c[1], z_p_in_c[2]))
    return coordinates


# Number of rotation rows (they come first) in ``equality_rows`` of each joint type.
ROTATION_ROW_COUNT: dict[str, int] = {
    "fixed": 3, "revolute": 2, "prismatic": 3, "cylindrical": 2, "spherical": 0,
    "planar": 2, "cylinder_plane": 1, "sphere_plane": 0,
}
_ROW_COUNT: dict[str, int] = {
    "fixed": 6, "revolute": 5, "prismatic": 5, "cylindrical": 4, "spherical": 3,
    "planar": 3, "cylinder_plane": 2, "sphere_plane": 1,
}
_EYE3 = np.eye(3)


def equality_rows(joint_type: str, parent_anchor2world: np.ndarray,
                  child_anchor2world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Errors (m,) [m or rad] and rows (m, 6) of the joint's bilateral constraints (module docstring).

    Rotation rows come first (``ROTATION_ROW_COUNT``), translation rows after.
    """
    count = _ROW_COUNT.get(joint_type)
    if count is None:
        raise InputError(f"joint type {joint_type!r} has no constraint rows")
    rotation_p = parent_anchor2world[:3, :3]
    rotation_c = child_anchor2world[:3, :3]
    offset_world = child_anchor2world[:3, 3] - parent_anchor2world[:3, 3]
    rows = np.zeros((count, 6))
    errors = np.empty(count)
    n_rotation = ROTATION_ROW_COUNT[joint_type]
    if joint_type in ("fixed", "prismatic"):  # rotation locked
        rows[:3, :3] = _EYE3
        errors[:3] = rotation_vector(rotation_c @ rotation_p.T)
    elif n_rotation == 2:  # the child's z stays parallel to the parent's z
        misalignment = cross3(rotation_p[:, 2], rotation_c[:, 2])
        rows[:2, :3] = rotation_p[:, :2].T
        errors[:2] = rotation_p[:, :2].T @ misalignment
    elif joint_type == "cylinder_plane":  # the cylinder axis (child x) stays in the plane (normal parent z)
        cylinder_axis_c = rotation_c[:, 0]
        errors[0] = cylinder_axis_c @ rotation_p[:, 2]
        rows[0, :3] = cross3(cylinder_axis_c, rotation_p[:, 2])
    if joint_type in ("fixed", "revolute", "spherical"):
        directions = _EYE3
    elif joint_type in ("prismatic", "cylindrical"):
        directions = rotation_p[:, :2].T
    else:  # plane joints: no motion along the normal
        directions = rotation_p[:, 2:3].T
    rows[n_rotation:, 3:] = directions
    errors[n_rotation:] = directions @ offset_world
    return errors, rows


class RangedJoint(Protocol):
    """What :func:`limit_rows` reads of a joint (a JointDef, or a reference integrator's JointConstraint)."""

    @property
    def type(self) -> str: ...
    @property
    def translation_range_m(self) -> tuple[float, float] | None: ...
    @property
    def rotation_range_rad(self) -> tuple[float, float] | None: ...


def limit_rows(joint: RangedJoint, parent_anchor2world: np.ndarray, child_anchor2world: np.ndarray,
               margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Violations (k,) and rows (k, 6) of the joint's active range limits, as one-sided constraints.

    A row is returned when a coordinate is within ``margin`` of (or beyond) a bound; its error is
    the signed distance into the allowed range (negative: violated), and the row is oriented so
    that a positive ``rows @ relative_twist`` moves back into the range.
    """
    if joint.translation_range_m is None and joint.rotation_range_rad is None:
        return np.zeros(0), np.zeros((0, 6))
    coordinates = joint_coordinates(joint.type, parent_anchor2world, child_anchor2world)
    rotation_p = parent_anchor2world[:3, :3]
    errors: list[float] = []
    rows: list[np.ndarray] = []
    zero = np.zeros(3)
    if joint.translation_range_m is not None:
        low, high = joint.translation_range_m
        if "translation_m" in coordinates:
            q = coordinates["translation_m"]
            z_p = rotation_p[:, 2]
            if q - low <= margin:
                errors.append(q - low)
                rows.append(np.concatenate([zero, z_p]))
            if high - q <= margin:
                errors.append(high - q)
                rows.append(np.concatenate([zero, -z_p]))
        if "plane_distance_m" in coordinates:
            r = coordinates["plane_distance_m"]
            offset = child_anchor2world[:3, 3] - parent_anchor2world[:3, 3]
            in_plane = offset - (offset @ rotation_p[:, 2]) * rotation_p[:, 2]
            if r > 1e-12:
                radial = in_plane / r
                if high - r <= margin:
                    errors.append(high - r)
                    rows.append(np.concatenate([zero, -radial]))
                if low > 0 and r - low <= margin:
                    errors.append(r - low)
                    rows.append(np.concatenate([zero, radial]))
    if joint.rotation_range_rad is not None and "rotation_rad" in coordinates:
        low, high = joint.rotation_range_rad
        theta = coordinates["rotation_rad"]
        axis = rotation_p[:, 2] if joint.type != "cylinder_plane" else child_anchor2world[:3, 0]
        if theta - low <= margin:
            errors.append(theta - low)
            rows.append(np.concatenate([axis, zero]))
        if high - theta <= margin:
            errors.append(high - theta)
            rows.append(np.concatenate([-axis, zero]))
    if not rows:
        return np.zeros(0), np.zeros((0, 6))
    return np.asarray(errors), np.asarray(rows)


def free_twist_basis(joint_type: str, anchor2world: np.ndarray) -> np.ndarray:
    """Orthonormal basis (6, k) of the joint's free relative twists at the anchor origin (scene frame)."""
    rows = equality_rows(joint_type, anchor2world, anchor2world)[1]
    return null_space(rows).T


def shift_rows(rows: np.ndarray, from_point_m: np.ndarray, to_point_m: np.ndarray) -> np.ndarray:
    """Rows (m, 6) acting on twists at ``from_point_m`` rewritten to act on twists at ``to_point_m``.

    With ``v_from = v_to + omega x (from - to)``: ``(r_w, r_v) -> (r_w + (from - to) x r_v, r_v)``.
    """
    if rows.size == 0:
        return rows.reshape(0, 6)
    lever = np.asarray(from_point_m, dtype=float) - np.asarray(to_point_m, dtype=float)
    shifted = rows.copy()
    shifted[:, :3] += cross3(lever, rows[:, 3:])
    return shifted


def project_twist(twist: np.ndarray, constraint_rows: np.ndarray, length_scale_m: float = 0.1) -> np.ndarray:
    """The twist (6,) nearest to ``twist`` (6,) that satisfies ``constraint_rows @ t = 0``.

    Nearness is measured with rotations weighted by ``length_scale_m`` (metres per radian),
    so that the result does not depend on the unit of length.
    """
    twist = np.asarray(twist, dtype=float)
    if constraint_rows.size == 0:
        return twist.copy()
    weight = np.array([length_scale_m] * 3 + [1.0] * 3)
    scaled_rows = constraint_rows / weight  # rows acting on the weighted twist
    basis = null_space(scaled_rows).T
    weighted = weight * twist
    return (basis @ (basis.T @ weighted)) / weight
