"""DOF analysis: geometric constraints to free-motion twist subspaces and joints (paper Table 1).

Method. Every constraint between a feature ``a`` (on the parent) and a feature ``b`` (on the
child) gives linear equations ``rows @ twist = 0`` on the instantaneous relative twist of the
child w.r.t. the parent at the analysed configuration. The free motion of a constraint set is
the null space of the stacked rows (an SVD, rows normalised to unit length, a singular value
counts as zero below ``Tolerances.rank`` times the largest); its dimension is the DOF.

Internally twists are ``(omega, v_hat)``: ``omega`` in rad/s and ``v_hat = v_ref / length_m``,
the velocity of a reference point (the centroid of the features) divided by the features'
spread, so that rows are dimensionless and equally well conditioned anywhere in the scene.
Reported twists are ``(omega, v)`` in the scene frame, ``v`` the velocity (m/s) of the point
at the scene origin.

Rotation classes (paper section 1.1): R0 any rotation, R1 about any axis parallel to the
constraint direction, R2 about the constraint axis, R3 about the constraint point, R4 none.
Translation classes: T0 any, T1 within the constraint plane, T2 along the constraint axis, T3
along the constraint direction, T4 none. ``classify`` reads the joint off the subspace.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import ConstraintError
from virdas_ros.core.features import Feature, SceneFeature
from virdas_ros.core.geometry import null_space, row_span, unit_rows

# Allowed (kind of a, kind of b) for each constraint type.
CONSTRAINT_TYPES: dict[str, tuple[tuple[str, str], ...]] = {
    "mate": (("plane", "plane"),),
    "align": (("plane", "plane"),),
    "insert": (("axis", "axis"),),
    "coincident": (("point", "point"),),
    "point_on_plane": (("point", "plane"), ("plane", "point")),
    "point_on_line": (("point", "axis"), ("axis", "point")),
    "line_on_plane": (("axis", "plane"), ("plane", "axis")),
    "parallel": (("plane", "plane"), ("axis", "axis")),
}
# Types for which ``offset_m`` is defined: a signed distance along the plane's normal.
OFFSET_TYPES = frozenset({"mate", "align", "point_on_plane", "line_on_plane"})

# Rotation and translation classes of the joints of Table 1, plus free.
TABLE_CLASSES: dict[str, tuple[str, str]] = {
    "fixed": ("R4", "T4"),
    "revolute": ("R2", "T4"),
    "prismatic": ("R4", "T2"),
    "cylindrical": ("R2", "T2"),
    "spherical": ("R3", "T4"),
    "planar": ("R1", "T1"),
    "cylinder_plane": ("R1+R2", "T1"),
    "sphere_plane": ("R3", "T1"),
    "free": ("R0", "T0"),
}
JOINT_TYPES: tuple[str, ...] = (*TABLE_CLASSES, "other")

# Solver stop: residual vector norm (dimensionless) regarded as exactly satisfied.
_SOLVE_EXACT = 1e-12


@dataclass(frozen=True)
class Limits:
    """Optional ranges of a relation, measured from the analysed configuration (0 = as given).

    ``rotation_rad``: (min, max) rotation about the joint axis, radians, right-handed about the
    axis direction. ``translation_m``: (min, max) displacement along the joint axis (prismatic,
    cylindrical) or the in-plane distance from the analysed position (plane joints), metres.
    """

    rotation_rad: tuple[float, float] | None = None
    translation_m: tuple[float, float] | None = None


@dataclass(frozen=True)
class Constraint:
    """A geometric constraint between feature ``a`` (parent side) and feature ``b`` (child side).

    ``offset_m``: signed distance of b's plane/point/line from a's plane along that plane's
    normal (mate, align, point_on_plane, line_on_plane only). ``weak``: a positioning aid that
    takes no part in the joint.
    """

    name: str
    type: str
    a: str
    b: str
    offset_m: float = 0.0
    weak: bool = False
    limits: Limits | None = None


@dataclass(frozen=True)
class Tolerances:
    """Tolerances of the analysis.

    ``distance_m`` and ``angle_rad``: a constraint holds at the given pose when its residual
    distance and angle are within these. ``consistency_distance_m``/``consistency_angle_rad``:
    constraints can hold together when the positioning solver brings every residual within these
    (kept tight when the pose tolerances are loose, as in capture). ``rank``: relative singular
    value below which a row direction counts as dependent (also used for the structural tests of
    ``classify``), dimensionless.
    """

    distance_m: float = 1e-6
    angle_rad: float = 1e-6
    rank: float = 1e-6
    consistency_distance_m: float = 1e-6
    consistency_angle_rad: float = 1e-6

    @property
    def consistency(self) -> Tolerances:
        """The consistency tolerances as pose tolerances (for ``Residual.holds``)."""
        return Tolerances(self.consistency_distance_m, self.consistency_angle_rad, self.rank)


@dataclass(frozen=True)
class Finding:
    """An expected non-success of an analysis, naming the constraints involved.

    ``kind``: "redundant" (removes no motion the others do not), "conflict" (cannot hold at the
    given pose or together), "weak_unsatisfied" (a weak constraint that does not hold; not an
    error), "empty_limits" (the ranges given on the relation do not overlap).
    """

    kind: str
    constraints: tuple[str, ...]
    message: str

    def to_dict(self) -> dict:
        return {"kind": self.kind, "constraints": list(self.constraints), "message": self.message}


@dataclass(frozen=True)
class Residual:
    """How far one constraint is from holding: ``distance_m`` metres, ``angle_rad`` radians."""

    distance_m: float
    angle_rad: float

    def holds(self, tolerances: Tolerances) -> bool:
        return self.distance_m <= tolerances.distance_m and self.angle_rad <= tolerances.angle_rad


@dataclass(frozen=True)
class Motion:
    """A free-motion subspace and its classes.

    ``twists_scene`` (dof, 6): orthonormal-in-internal-units basis of twists ``(omega [rad/s],
    v [m/s] of the scene origin)``; ``rotation``/``translation``: class labels; ``joint``: name.
    """

    joint: str
    rotation: str
    translation: str
    dof: int
    twists_scene: np.ndarray


@dataclass(frozen=True)
class JointResult:
    """The joint between a parent and a child part read off their strong constraints.

    Geometry is in the scene frame at the analysed configuration: ``axis_point_scene`` and
    ``axis_direction_scene`` (3,) m and unit, for revolute/prismatic/cylindrical and the cylinder
    of cylinder_plane; ``plane_point_scene``/``plane_normal_scene`` (3,) for planar,
    cylinder_plane, sphere_plane (normal: the parent's outward normal); ``center_scene`` (3,) m
    for spherical and sphere_plane; ``child2parent`` (4, 4) for every joint. ``child2scene``
    (4, 4) is the child pose used (the given pose, polished to satisfy the constraints exactly).
    """

    parent: str
    child: str
    motion: Motion
    strong: tuple[str, ...]
    weak: tuple[str, ...]
    findings: tuple[Finding, ...]
    constraint_motions: dict[str, Motion]
    child2scene: np.ndarray
    child2parent: np.ndarray
    axis_point_scene: np.ndarray | None = None
    axis_direction_scene: np.ndarray | None = None
    plane_point_scene: np.ndarray | None = None
    plane_normal_scene: np.ndarray | None = None
    center_scene: np.ndarray | None = None
    limits: Limits | None = None

    @property
    def joint(self) -> str:
        return self.motion.joint

    @property
    def dof(self) -> int:
        return self.motion.dof

    @property
    def ok(self) -> bool:
        """True when no finding is a conflict or an empty range."""
        return not any(f.kind in ("conflict", "empty_limits") for f in self.findings)

    def to_dict(self) -> dict:
        """JSON-ready dictionary (lists of floats, scene frame)."""
        out: dict = {
            "parent": self.parent, "child": self.child, "joint": self.joint,
            "rotation": self.motion.rotation, "translation": self.motion.translation,
            "dof": self.dof,
        }
        if self.axis_direction_scene is not None:
            out["axis"] = {"point": _list(self.axis_point_scene), "direction": _list(self.axis_direction_scene)}
        if self.plane_normal_scene is not None:
            out["plane"] = {"point": _list(self.plane_point_scene), "normal": _list(self.plane_normal_scene)}
        if self.center_scene is not None:
            out["center"] = _list(self.center_scene)
        if self.joint == "fixed":
            quat = Rotation.from_matrix(self.child2parent[:3, :3]).as_quat()
            out["relative"] = {"position": _list(self.child2parent[:3, 3]), "orientation": _list(quat)}
        if self.limits is not None:
            out["limits"] = {
                key: list(value) for key, value in
                (("rotation", self.limits.rotation_rad), ("translation", self.limits.translation_m))
                if value is not None
            }
        out["constraints"] = {
            name: {"rotation": m.rotation, "translation": m.translation, "dof": m.dof}
            for name, m in self.constraint_motions.items()
        }
        out["findings"] = [f.to_dict() for f in self.findings]
        out["weak"] = list(self.weak)
        out["ok"] = self.ok
        return out


def _list(array: np.ndarray | None) -> list[float] | None:
    return None if array is None else [float(x) for x in np.where(np.abs(array) < 1e-15, 0.0, array)]


# ---------------------------------------------------------------------------------------------
# Validation at the boundary


def validate_constraint(constraint: Constraint, features: Mapping[str, Feature]) -> None:
    """Raise ConstraintError naming ``constraint`` if its type, features or numbers are bad."""
    where = f"constraint {constraint.name!r}"
    if constraint.type not in CONSTRAINT_TYPES:
        raise ConstraintError(
            f"{where}: unknown type {constraint.type!r}; expected one of {', '.join(CONSTRAINT_TYPES)}")
    for role in ("a", "b"):
        feature_name = getattr(constraint, role)
        if feature_name not in features:
            raise ConstraintError(f"{where}: unknown feature {feature_name!r}")
    fa, fb = features[constraint.a], features[constraint.b]
    if (fa.kind, fb.kind) not in CONSTRAINT_TYPES[constraint.type]:
        allowed = " or ".join(f"{x}/{y}" for x, y in CONSTRAINT_TYPES[constraint.type])
        raise ConstraintError(
            f"{where}: type {constraint.type!r} needs features {allowed}, got {fa.kind} {fa.name!r} "
            f"and {fb.kind} {fb.name!r}")
    if fa.part == fb.part:
        raise ConstraintError(f"{where}: features {fa.name!r} and {fb.name!r} are both on part {fa.part!r}")
    if not np.isfinite(constraint.offset_m):
        raise ConstraintError(f"{where}: offset must be finite, got {constraint.offset_m}")
    if constraint.offset_m != 0.0 and constraint.type not in OFFSET_TYPES:
        raise ConstraintError(
            f"{where}: offset is not defined for type {constraint.type!r} "
            f"(only for {', '.join(sorted(OFFSET_TYPES))})")
    _validate_limits(constraint.limits, where)


def _validate_limits(limits: Limits | None, where: str) -> None:
    if limits is None:
        return
    for label, pair in (("rotation", limits.rotation_rad), ("translation", limits.translation_m)):
        if pair is None:
            continue
        if len(pair) != 2 or not all(np.isfinite(pair)) or pair[0] > pair[1]:
            raise ConstraintError(f"{where}: limits {label} must be finite [min, max] with min <= max, got {list(pair)}")


# ---------------------------------------------------------------------------------------------
# Constraint rows and residuals


@dataclass(frozen=True)
class _Frame:
    """Reference point ``center_scene`` (3,) m and length ``length_m`` for dimensionless twists."""

    center_scene: np.ndarray
    length_m: float

    def hat(self, point_scene: np.ndarray) -> np.ndarray:
        return (point_scene - self.center_scene) / self.length_m


def _frame_of(features: Sequence[SceneFeature]) -> _Frame:
    """Centroid and spread (floored at 1 mm) of the features' points, by unique name."""
    unique = {f.name: f.point_scene for f in features}
    points = np.array([unique[name] for name in sorted(unique)]) if unique else np.zeros((1, 3))
    center = points.mean(axis=0)
    spread = float(np.max(np.linalg.norm(points - center, axis=1)))
    return _Frame(center, max(spread, 1e-3))


def _perp_basis(direction: np.ndarray) -> np.ndarray:
    """Two unit vectors (2, 3) orthogonal to the unit ``direction`` and to each other."""
    helper = np.eye(3)[int(np.argmin(np.abs(direction)))]
    e1 = np.cross(direction, helper)
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(direction, e1)])


def _point_rows(point_hat: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Rows fixing the velocity of ``point_hat`` along each of ``directions`` (m, 3)."""
    directions = np.atleast_2d(directions)
    return np.hstack([np.cross(point_hat, directions), directions])


def _orientation_rows(directions: np.ndarray) -> np.ndarray:
    """Rows forbidding rotation about each of ``directions`` (m, 3)."""
    directions = np.atleast_2d(directions)
    return np.hstack([directions, np.zeros_like(directions)])


def _pick(fa: SceneFeature, fb: SceneFeature, kind: str) -> tuple[SceneFeature, SceneFeature]:
    """(the feature of ``kind``, the other one)."""
    return (fa, fb) if fa.kind == kind else (fb, fa)


def constraint_rows(ctype: str, fa: SceneFeature, fb: SceneFeature, frame: _Frame) -> np.ndarray:
    """Linear equations (m, 6) on the dimensionless relative twist left free by one constraint."""
    if ctype in ("mate", "align"):
        n = fa.direction
        return np.vstack([_orientation_rows(_perp_basis(n)), _point_rows(frame.hat(fa.point_scene), n)])
    if ctype == "insert":
        perp = _perp_basis(fa.direction)
        return np.vstack([_orientation_rows(perp), _point_rows(frame.hat(fa.point_scene), perp)])
    if ctype == "coincident":
        return _point_rows(frame.hat(fa.point_scene), np.eye(3))
    if ctype == "point_on_plane":
        point, plane = _pick(fa, fb, "point")
        return _point_rows(frame.hat(point.point_scene), plane.direction)
    if ctype == "point_on_line":
        point, line = _pick(fa, fb, "point")
        return _point_rows(frame.hat(point.point_scene), _perp_basis(line.direction))
    if ctype == "line_on_plane":
        line, plane = _pick(fa, fb, "axis")
        n = plane.direction
        return np.vstack([
            _orientation_rows(_unit_or_zero(np.cross(line.direction, n))),
            _point_rows(frame.hat(line.point_scene), n),
        ])
    if ctype == "parallel":
        return _orientation_rows(_perp_basis(fa.direction))
    raise ConstraintError(f"unknown constraint type {ctype!r}")


def _unit_or_zero(vector: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(vector)
    return vector / norm if norm > 1e-15 else vector


def _angle(u: np.ndarray, w: np.ndarray) -> float:
    """Angle (rad) between unit vectors ``u`` and ``w``."""
    return float(np.arctan2(np.linalg.norm(np.cross(u, w)), np.dot(u, w)))


def _line_angle(u: np.ndarray, w: np.ndarray) -> float:
    """Angle (rad, in [0, pi/2]) between the lines of unit directions ``u`` and ``w``."""
    return float(np.arctan2(np.linalg.norm(np.cross(u, w)), abs(np.dot(u, w))))


def constraint_residual(
    ctype: str, fa: SceneFeature, fb: SceneFeature, offset_m: float, length_m: float = 1.0,
) -> tuple[Residual, np.ndarray]:
    """Residual of one constraint and a smooth residual vector (dimensionless, for the solver)."""
    if ctype in ("mate", "align"):
        na, nb = fa.direction, fb.direction
        gap = float(np.dot(na, fb.point_scene - fa.point_scene)) - offset_m
        target = -nb if ctype == "mate" else nb
        return Residual(abs(gap), _angle(na, target)), np.r_[gap / length_m, na - target]
    if ctype == "insert":
        na, nb = fa.direction, fb.direction
        lateral = _reject(fb.point_scene - fa.point_scene, na)
        return Residual(float(np.linalg.norm(lateral)), _line_angle(na, nb)), np.r_[lateral / length_m, np.cross(na, nb)]
    if ctype == "coincident":
        delta = fb.point_scene - fa.point_scene
        return Residual(float(np.linalg.norm(delta)), 0.0), delta / length_m
    if ctype == "point_on_plane":
        point, plane = _pick(fa, fb, "point")
        gap = float(np.dot(plane.direction, point.point_scene - plane.point_scene)) - offset_m
        return Residual(abs(gap), 0.0), np.array([gap / length_m])
    if ctype == "point_on_line":
        point, line = _pick(fa, fb, "point")
        lateral = _reject(point.point_scene - line.point_scene, line.direction)
        return Residual(float(np.linalg.norm(lateral)), 0.0), lateral / length_m
    if ctype == "line_on_plane":
        line, plane = _pick(fa, fb, "axis")
        n, u = plane.direction, line.direction
        gap = float(np.dot(n, line.point_scene - plane.point_scene)) - offset_m
        tilt = float(np.arctan2(abs(np.dot(n, u)), np.linalg.norm(np.cross(n, u))))
        return Residual(abs(gap), tilt), np.array([gap / length_m, np.dot(n, u)])
    if ctype == "parallel":
        na, nb = fa.direction, fb.direction
        return Residual(0.0, _line_angle(na, nb)), np.cross(na, nb)
    raise ConstraintError(f"unknown constraint type {ctype!r}")


def _reject(vector: np.ndarray, unit: np.ndarray) -> np.ndarray:
    """Component of ``vector`` orthogonal to ``unit``."""
    return vector - np.dot(vector, unit) * unit


# ---------------------------------------------------------------------------------------------
# Subspaces


def rank_of(rows: np.ndarray, rank_tol: float) -> int:
    """Numerical rank of ``rows`` (m, 6) after row normalisation."""
    rows = unit_rows(np.reshape(rows, (-1, 6)))
    if len(rows) == 0:
        return 0
    s = np.linalg.svd(rows, compute_uv=False)
    return int(np.sum(s > rank_tol * s[0]))


def free_twists(rows: np.ndarray, rank_tol: float) -> np.ndarray:
    """Orthonormal basis (k, 6) of the twists satisfying ``rows @ twist = 0``.

    The rows are normalised first so that ``rank_tol`` compares constraints of different units
    (rotation and translation rows) on one scale.
    """
    return null_space(unit_rows(np.reshape(rows, (-1, 6))), rank_tol)


@dataclass(frozen=True)
class _Split:
    """Rotation directions (r, 3) and pure-translation directions (t, 3) of a twist basis."""

    basis: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray

    def twist_v(self, omega: np.ndarray) -> np.ndarray:
        """Velocity part of the twist in the subspace with rotation ``omega``, modulo pure translations."""
        coeffs = np.linalg.lstsq(self.basis[:, :3].T, omega, rcond=None)[0]
        v = coeffs @ self.basis[:, 3:]
        t = self.translations
        return v - t.T @ (t @ v) if len(t) else v

    def contains_rotation(self, direction: np.ndarray, tol: float) -> bool:
        return len(self.rotations) > 0 and bool(np.linalg.norm(self.rotations @ direction) > 1.0 - tol)


def _split(basis: np.ndarray, tol: float) -> _Split:
    if len(basis) == 0:
        return _Split(basis, np.zeros((0, 3)), np.zeros((0, 3)))
    u, s, vt = np.linalg.svd(basis[:, :3], full_matrices=True)
    r = int(np.sum(s > tol))
    pure = u[:, r:].T @ basis
    return _Split(basis, vt[:r], row_span(pure[:, 3:], tol))


# ---------------------------------------------------------------------------------------------
# Classification


@dataclass(frozen=True)
class _Shape:
    """A classified subspace in dimensionless coordinates (points relative to the frame)."""

    joint: str
    rotation: str
    translation: str
    axis_direction: np.ndarray | None = None
    axis_point_hat: np.ndarray | None = None  # from the twist: the axis point nearest the centre
    plane_normal: np.ndarray | None = None
    center_hat: np.ndarray | None = None  # spherical: exact; sphere_plane: component across n
    translation_direction: np.ndarray | None = None  # ``other`` with one pure translation


def _present(value: np.ndarray | None, shape: _Shape, what: str) -> np.ndarray:
    """``value`` of ``shape``, which its joint type always sets (the classification gives it)."""
    if value is None:
        raise ConstraintError(f"a {shape.joint} joint's shape has no {what}")
    return value


def classify(basis: np.ndarray, tol: float) -> _Shape:
    """Read the joint off a free-motion basis (k, 6) in dimensionless twist coordinates.

    fixed k=0; free k=6; prismatic: one pure translation; revolute: one zero-pitch screw;
    cylindrical: a zero-pitch rotation plus the translation along its axis; spherical: three
    rotations about a common point; planar: rotation about n plus the translations across n;
    cylinder_plane: rotations about n and about an axis across n, translations across n;
    sphere_plane: rotations about a point, translations across n. Anything else is ``other``.
    """
    split = _split(basis, tol)
    k, r, t = len(basis), len(split.rotations), len(split.translations)
    shape = _match_table(split, k, r, t, tol)
    if shape is not None:
        return shape
    direction = split.translations[0] if t == 1 else None
    return _Shape("other", _rotation_label(split, tol), _translation_label(t), translation_direction=direction)


def _match_table(split: _Split, k: int, r: int, t: int, tol: float) -> _Shape | None:
    if k == 0:
        return _Shape("fixed", "R4", "T4")
    if k == 6:
        return _Shape("free", "R0", "T0")
    if (k, r) == (1, 0):
        return _Shape("prismatic", "R4", "T2", axis_direction=split.translations[0])
    if (k, r) == (1, 1) or ((k, r, t) == (2, 1, 1) and abs(split.translations[0] @ split.rotations[0]) > 1 - tol):
        return _screw_axis(split, "revolute" if k == 1 else "cylindrical", tol)
    if (k, r, t) == (3, 3, 0):
        return _spherical(split, tol)
    if (k, r, t) in ((3, 1, 2), (4, 2, 2), (5, 3, 2)):
        return _plane_joint(split, k, tol)
    return None


def _screw_axis(split: _Split, joint: str, tol: float) -> _Shape | None:
    u = split.rotations[0]
    v = split.twist_v(u)
    if abs(u @ v) > tol:
        return None  # a helical motion
    return _Shape(joint, *TABLE_CLASSES[joint], axis_direction=u, axis_point_hat=np.cross(u, v))


def _spherical(split: _Split, tol: float) -> _Shape | None:
    m = np.column_stack([split.twist_v(e) for e in np.eye(3)])  # v = m @ omega
    if np.linalg.norm(m + m.T) > tol * max(1.0, float(np.linalg.norm(m))):
        return None
    center = np.array([m[2, 1], m[0, 2], m[1, 0]])  # m = [c]x, v = c x omega
    return _Shape("spherical", "R3", "T4", center_hat=center)


def _plane_joint(split: _Split, k: int, tol: float) -> _Shape | None:
    n = np.cross(*split.translations)
    n /= np.linalg.norm(n)
    if not split.contains_rotation(n, tol) or abs(n @ split.twist_v(n)) > tol:
        return None
    if k == 3:
        return _Shape("planar", "R1", "T1", plane_normal=n)
    if k == 4:
        axis = split.rotations - np.outer(split.rotations @ n, n)
        u = row_span(axis, tol)[0]
        return _Shape("cylinder_plane", "R1+R2", "T1", axis_direction=u, plane_normal=n)
    w = np.array([n @ split.twist_v(e) for e in np.eye(3)])  # n . v = w . omega, w = n x c
    if abs(w @ n) > tol:
        return None
    return _Shape("sphere_plane", "R3", "T1", plane_normal=n, center_hat=np.cross(w, n))


def _rotation_label(split: _Split, tol: float) -> str:
    """Paper class of the rotations of a subspace that is not a Table 1 joint (descriptive)."""
    r, t = len(split.rotations), len(split.translations)
    if r == 0:
        return "R4"
    if r == 3:
        return "R0" if t == 3 else "R3"
    across = [d for d in split.rotations if t >= 2 and _spans_across(split.translations, d, tol)]
    if r == 1:
        return "R1" if across else "R2"
    return "R1+R2" if across else "R2+R2"


def _spans_across(translations: np.ndarray, direction: np.ndarray, tol: float) -> bool:
    """True if the translations contain every direction orthogonal to ``direction``."""
    return all(np.linalg.norm(translations @ e) > 1 - tol for e in _perp_basis(direction))


def _translation_label(t: int) -> str:
    return {0: "T4", 1: "T3", 2: "T1", 3: "T0"}[t]


# ---------------------------------------------------------------------------------------------
# Positioning solver (Gauss-Newton on the child pose)


def _delta_transform(x: np.ndarray, frame: _Frame) -> np.ndarray:
    """Scene-frame rigid motion (4, 4) of the dimensionless twist ``x`` (6,) about the frame centre."""
    rotation = Rotation.from_rotvec(x[:3]).as_matrix()
    delta = np.eye(4)
    delta[:3, :3] = rotation
    delta[:3, 3] = frame.center_scene - rotation @ frame.center_scene + frame.length_m * x[3:]
    return delta


def _move(feature: SceneFeature, delta: np.ndarray) -> SceneFeature:
    direction = None if feature.direction_scene is None else delta[:3, :3] @ feature.direction_scene
    point = delta[:3, :3] @ feature.point_scene + delta[:3, 3]
    return SceneFeature(feature.name, feature.part, feature.kind, point, direction)


def _features_after(scene: Mapping[str, SceneFeature], child: str, delta: np.ndarray) -> dict[str, SceneFeature]:
    return {name: (_move(f, delta) if f.part == child else f) for name, f in scene.items()}


def _stacked_residual(constraints: Sequence[Constraint], scene: Mapping[str, SceneFeature], length_m: float) -> np.ndarray:
    parts = [constraint_residual(c.type, scene[c.a], scene[c.b], c.offset_m, length_m)[1] for c in constraints]
    return np.concatenate(parts) if parts else np.zeros(0)


def solve_child_pose(
    constraints: Sequence[Constraint], scene: Mapping[str, SceneFeature], child: str, frame: _Frame,
    max_iterations: int = 60,
) -> np.ndarray:
    """Scene-frame motion (4, 4) of the child that best satisfies ``constraints`` (least squares).

    A local Gauss-Newton search from the given pose with a minimum-norm step, so that motion the
    constraints leave free is not used: the child moves as little as needed.
    """
    delta = np.eye(4)
    residual = lambda d: _stacked_residual(constraints, _features_after(scene, child, d), frame.length_m)  # noqa: E731
    current = residual(delta)
    for _ in range(max_iterations):
        if np.linalg.norm(current) < _SOLVE_EXACT:
            break
        jacobian = _jacobian(residual, delta, frame)
        step = -np.linalg.lstsq(jacobian, current, rcond=1e-10)[0]
        accepted = _line_search(residual, delta, step, frame, current @ current)
        if accepted is None:
            break
        delta, current = accepted
    return delta


def _jacobian(residual, delta: np.ndarray, frame: _Frame, h: float = 1e-6) -> np.ndarray:
    columns = []
    for e in np.eye(6):
        plus = residual(_delta_transform(h * e, frame) @ delta)
        minus = residual(_delta_transform(-h * e, frame) @ delta)
        columns.append((plus - minus) / (2 * h))
    return np.column_stack(columns)


def _line_search(residual, delta, step, frame, cost):
    scale = 1.0
    for _ in range(30):
        candidate = _delta_transform(scale * step, frame) @ delta
        value = residual(candidate)
        if value @ value < cost:
            return candidate, value
        scale *= 0.5
    return None


# ---------------------------------------------------------------------------------------------
# Pair analysis


def constraint_motion(constraint: Constraint, scene: Mapping[str, SceneFeature], tolerances: Tolerances = Tolerances()) -> Motion:
    """The free motion (classes, DOF, twists) that one constraint alone leaves."""
    fa, fb = scene[constraint.a], scene[constraint.b]
    frame = _frame_of([fa, fb])
    return _motion(constraint_rows(constraint.type, fa, fb, frame), frame, tolerances.rank, [fa, fb])[0]


def _motion(rows: np.ndarray, frame: _Frame, rank_tol: float, features) -> tuple[Motion, _Shape]:
    """Free motion of ``rows`` with its shape; one translation along an axis feature is T2."""
    basis = free_twists(rows, rank_tol)
    shape = classify(basis, rank_tol)
    if shape.translation_direction is not None and _along_constraint_axis(shape.translation_direction, features):
        shape = replace(shape, translation="T2")
    motion = Motion(shape.joint, shape.rotation, shape.translation, len(basis), _to_scene_twists(basis, frame))
    return motion, shape


def _along_constraint_axis(direction: np.ndarray, features) -> bool:
    """True if ``direction`` is an axis feature's, or the intersection line of two plane features."""
    if any(f.kind == "axis" and _parallel(f.direction_scene, direction) for f in features):
        return True
    normals = [f.direction_scene for f in features if f.kind == "plane" and abs(f.direction_scene @ direction) < 1e-6]
    return any(np.linalg.norm(np.cross(n1, n2)) > 1e-6 for n1, n2 in itertools.combinations(normals, 2))


def _to_scene_twists(basis: np.ndarray, frame: _Frame) -> np.ndarray:
    """Dimensionless twists (k, 6) to (omega, v of the scene origin) in rad/s and m/s."""
    omega = basis[:, :3]
    v_center = basis[:, 3:] * frame.length_m
    return np.hstack([omega, v_center - np.cross(omega, frame.center_scene)])


def analyze_pair(
    parent: str,
    child: str,
    constraints: Sequence[Constraint],
    features: Mapping[str, Feature],
    part2scene: Mapping[str, np.ndarray],
    tolerances: Tolerances = Tolerances(),
) -> JointResult:
    """Derive the joint of ``child`` w.r.t. ``parent`` from the constraints between them.

    ``constraints`` must be validated (``validate_constraint``) and join exactly these two parts;
    ``part2scene`` maps part names to (4, 4) poses (missing = identity). Weak constraints take no
    part in the joint; they are checked as positioning aids. The result does not depend on the
    order of ``constraints``.
    """
    constraints = sorted(constraints, key=lambda c: c.name)
    strong = [c for c in constraints if not c.weak]
    weak = [c for c in constraints if c.weak]
    scene = _scene_features(constraints, features, part2scene)
    child_delta, findings = _position(strong, weak, scene, child, tolerances)
    scene = _features_after(scene, child, child_delta)
    return _joint_result(parent, child, strong, weak, scene, child_delta, part2scene, findings, tolerances)


def _scene_features(constraints, features, part2scene) -> dict[str, SceneFeature]:
    names = sorted({n for c in constraints for n in (c.a, c.b)})
    return {n: features[n].in_scene(_pose(part2scene, features[n].part)) for n in names}


def _pose(part2scene: Mapping[str, np.ndarray], part: str) -> np.ndarray:
    pose = part2scene.get(part)
    return np.eye(4) if pose is None else np.asarray(pose, dtype=float)


def residuals(constraints: Sequence[Constraint], scene: Mapping[str, SceneFeature]) -> dict[str, Residual]:
    """Residual of each constraint at the configuration of ``scene``."""
    return {c.name: constraint_residual(c.type, scene[c.a], scene[c.b], c.offset_m)[0] for c in constraints}


def _position(strong, weak, scene, child, tolerances) -> tuple[np.ndarray, list[Finding]]:
    """Child motion to the configuration analysed, and the position findings.

    Strong constraints must hold at the given pose; the pose is then polished so that they hold
    exactly (a move within tolerance). If they do not hold, a configuration satisfying the strong
    and weak ones (weak ones aid positioning), else the strong ones alone, is searched from the
    given pose: found -> a conflict at the given pose per violated constraint; not found -> one
    conflict naming every strong constraint left unsatisfied.
    """
    frame = _frame_of(list(scene.values()))
    given = residuals(strong + weak, scene)
    violated = [c.name for c in strong if not given[c.name].holds(tolerances)]
    findings: list[Finding] = []
    if not violated:
        delta = solve_child_pose(strong, scene, child, frame)
        polished = residuals(strong, _features_after(scene, child, delta))
        if not all(r.holds(tolerances.consistency) for r in polished.values()):
            findings.append(_no_configuration(strong, _features_after(scene, child, delta), tolerances.consistency))
    else:
        delta, reached = _search(strong, weak, scene, child, frame, tolerances)
        if reached:
            findings += [_not_at_pose(name, given[name]) for name in violated]
        else:
            findings.append(_no_configuration(strong, _features_after(scene, child, delta), tolerances.consistency))
    at = residuals(weak, _features_after(scene, child, delta))
    findings += [_weak_unsatisfied(c.name, at[c.name]) for c in weak if not at[c.name].holds(tolerances)]
    return delta, findings


def _search(strong, weak, scene, child, frame, tolerances) -> tuple[np.ndarray, bool]:
    for group in (strong + weak, strong):
        delta = solve_child_pose(group, scene, child, frame)
        at = residuals(group, _features_after(scene, child, delta))
        if all(r.holds(tolerances.consistency) for r in at.values()):
            return delta, True
    return delta, False


def _not_at_pose(name: str, residual: Residual) -> Finding:
    return Finding("conflict", (name,), (
        f"constraint {name!r} does not hold at the given pose (distance {residual.distance_m:.3g} m, "
        f"angle {residual.angle_rad:.3g} rad); the joint is derived at the nearest pose where all "
        f"strong constraints hold"))


def _no_configuration(strong, scene, tolerances) -> Finding:
    at = residuals(strong, scene)
    names = tuple(c.name for c in strong if not at[c.name].holds(tolerances)) or tuple(c.name for c in strong)
    quoted = ", ".join(repr(n) for n in names)
    worst = max(at.values(), key=lambda r: (r.distance_m, r.angle_rad))
    return Finding("conflict", names, (
        f"constraints {quoted} cannot hold together: no configuration near the given pose satisfies "
        f"them (best residual distance {worst.distance_m:.3g} m, angle {worst.angle_rad:.3g} rad)"))


def _weak_unsatisfied(name: str, residual: Residual) -> Finding:
    return Finding("weak_unsatisfied", (name,), (
        f"weak constraint {name!r} does not hold together with the strong ones (distance "
        f"{residual.distance_m:.3g} m, angle {residual.angle_rad:.3g} rad); it takes no part in the joint"))


def _joint_result(parent, child, strong, weak, scene, child_delta, part2scene, findings, tolerances) -> JointResult:
    frame = _frame_of([f for c in strong for f in (scene[c.a], scene[c.b])])
    rows = {c.name: constraint_rows(c.type, scene[c.a], scene[c.b], frame) for c in strong}
    stacked = np.vstack(list(rows.values())) if rows else np.zeros((0, 6))
    motion, shape = _motion(stacked, frame, tolerances.rank, _strong_features(strong, scene))
    findings = findings + _redundancy(rows, tolerances.rank)
    limits, limit_findings = _intersect_limits(strong)
    child2scene = child_delta @ _pose(part2scene, child)
    child2parent = np.linalg.inv(_pose(part2scene, parent)) @ child2scene
    geometry = _geometry(shape, frame, strong, scene, parent)
    return JointResult(
        parent, child, motion, tuple(c.name for c in strong), tuple(c.name for c in weak),
        tuple(findings + limit_findings), {c.name: constraint_motion(c, scene, tolerances) for c in strong},
        child2scene, child2parent, limits=limits, **geometry,
    )


def _redundancy(rows: Mapping[str, np.ndarray], rank_tol: float) -> list[Finding]:
    """One finding per strong constraint whose rows remove no motion the others do not."""
    names = list(rows)
    total = rank_of(np.vstack(list(rows.values())), rank_tol) if rows else 0
    findings = []
    for name in names:
        others = [rows[n] for n in names if n != name]
        if others and rank_of(np.vstack(others), rank_tol) == total:
            overlap = tuple(n for n in names if n != name and _overlaps(rows[name], rows[n], rank_tol))
            partners = ", ".join(repr(n) for n in overlap) if overlap else "the others together"
            findings.append(Finding("redundant", (name, *overlap), (
                f"constraint {name!r} is redundant: without it the motion is the same "
                f"(it overlaps {partners})")))
    return findings


def _overlaps(rows_a: np.ndarray, rows_b: np.ndarray, rank_tol: float) -> bool:
    return rank_of(np.vstack([rows_a, rows_b]), rank_tol) < rank_of(rows_a, rank_tol) + rank_of(rows_b, rank_tol)


def _intersect_limits(strong: Sequence[Constraint]) -> tuple[Limits | None, list[Finding]]:
    given = [c for c in strong if c.limits is not None]
    if not given:
        return None, []
    ranges: dict[str, tuple[float, float] | None] = {}
    findings: list[Finding] = []
    for key in ("rotation_rad", "translation_m"):
        pairs = [(c.name, getattr(c.limits, key)) for c in given if getattr(c.limits, key) is not None]
        if not pairs:
            ranges[key] = None
            continue
        low, high = max(p[0] for _, p in pairs), min(p[1] for _, p in pairs)
        ranges[key] = (low, high)
        if low > high:
            names = tuple(n for n, _ in pairs)
            findings.append(Finding("empty_limits", names, (
                f"the {key.split('_')[0]} limits of {', '.join(repr(n) for n in names)} do not overlap")))
    return Limits(**ranges), findings


# ---------------------------------------------------------------------------------------------
# Joint parameters from the constraint geometry


def _geometry(shape: _Shape, frame: _Frame, strong, scene, parent: str) -> dict:
    """Scene-frame joint parameters for ``JointResult`` (keyword arguments)."""
    features = _strong_features(strong, scene)
    out: dict = {}
    if shape.joint in ("revolute", "cylindrical"):
        out["axis_direction_scene"] = _oriented_axis(_present(shape.axis_direction, shape, "axis"), features, parent)
        out["axis_point_scene"] = frame.center_scene + frame.length_m * _present(shape.axis_point_hat, shape, "axis point")
    elif shape.joint == "prismatic":
        direction = _oriented_axis(_present(shape.axis_direction, shape, "axis"), features, parent)
        out["axis_direction_scene"] = direction
        out["axis_point_scene"] = _line_locus(direction, features, frame)
    elif shape.joint == "spherical":
        out["center_scene"] = frame.center_scene + frame.length_m * _present(shape.center_hat, shape, "centre")
    if shape.plane_normal is not None:
        normal = _oriented_normal(shape.plane_normal, features, parent)
        out["plane_normal_scene"] = normal
        out["plane_point_scene"] = _plane_locus(normal, features, frame, parent)
    if shape.joint == "cylinder_plane":
        direction = _oriented_axis(_present(shape.axis_direction, shape, "axis"), features, parent)
        out["axis_direction_scene"] = direction
        out["axis_point_scene"] = _line_locus(direction, features, frame)
    if shape.joint == "sphere_plane":
        out["center_scene"] = _sphere_plane_center(shape, frame, features)
    return out


def _strong_features(strong, scene) -> list[SceneFeature]:
    """Features of the strong constraints, each once, in constraint-name order."""
    seen: dict[str, SceneFeature] = {}
    for c in strong:
        for name in (c.a, c.b):
            seen.setdefault(name, scene[name])
    return list(seen.values())


def _parallel(u: np.ndarray, w: np.ndarray, tol: float = 1e-6) -> bool:
    return abs(abs(float(u @ w)) - 1.0) < tol


def _oriented_axis(direction: np.ndarray, features, parent: str) -> np.ndarray:
    """Give ``direction`` a sign from the geometry: an axis feature (parent first), else two planes."""
    for owner_first in (True, False):
        for f in features:
            if f.kind == "axis" and (f.part == parent) == owner_first and _parallel(f.direction_scene, direction):
                return f.direction_scene.copy()
    normals = [f.direction_scene for f in features if f.kind == "plane" and abs(f.direction_scene @ direction) < 1e-6]
    for n1, n2 in itertools.combinations(normals, 2):
        cross = np.cross(n1, n2)
        if np.linalg.norm(cross) > 1e-6:
            return np.sign(cross @ direction) * direction
    return direction * np.sign(direction[np.argmax(np.abs(direction))])


def _oriented_normal(normal: np.ndarray, features, parent: str) -> np.ndarray:
    """The parent's outward plane normal if it has a parallel plane, else minus the child's."""
    for owner_first in (True, False):
        for f in features:
            if f.kind == "plane" and (f.part == parent) == owner_first and _parallel(f.direction_scene, normal):
                return f.direction_scene.copy() if owner_first else -f.direction_scene
    return normal * np.sign(normal[np.argmax(np.abs(normal))])


def _line_locus(direction: np.ndarray, features, frame: _Frame) -> np.ndarray:
    """Point nearest the frame centre on the line of ``direction`` best lying on the features.

    Uses axis features parallel to the direction, else planes containing it and points.
    """
    eqs = [(_perp_basis(f.direction_scene), f.point_scene) for f in features
           if f.kind == "axis" and _parallel(f.direction_scene, direction)]
    if not eqs:
        eqs = [(f.direction_scene[None, :], f.point_scene) for f in features
               if f.kind == "plane" and abs(f.direction_scene @ direction) < 1e-6]
        eqs += [(_perp_basis(direction), f.point_scene) for f in features if f.kind == "point"]
    return _least_squares_point(eqs, frame)


def _plane_locus(normal: np.ndarray, features, frame: _Frame, parent: str) -> np.ndarray:
    """The frame centre projected onto the parent's plane of ``normal`` (else any such plane)."""
    planes = [f for f in features if f.kind == "plane" and _parallel(f.direction_scene, normal)]
    own = [f for f in planes if f.part == parent] or planes
    eqs = [(normal[None, :], f.point_scene) for f in own]
    return _least_squares_point(eqs, frame)


def _least_squares_point(eqs, frame: _Frame) -> np.ndarray:
    """Minimum-distance-from-centre solution of ``rows @ x = rows @ point`` over ``eqs``."""
    if not eqs:
        return frame.center_scene.copy()
    a = np.vstack([rows for rows, _ in eqs])
    b = np.concatenate([rows @ frame.hat(point) for rows, point in eqs])
    x_hat = np.linalg.lstsq(a, b, rcond=1e-8)[0]
    return frame.center_scene + frame.length_m * x_hat


def _sphere_plane_center(shape: _Shape, frame: _Frame, features) -> np.ndarray:
    """Centre line from the twists, height along the normal from the point features."""
    n = _present(shape.plane_normal, shape, "plane normal")
    base = frame.center_scene + frame.length_m * _present(shape.center_hat, shape, "centre")
    points = [f.point_scene for f in features if f.kind == "point"
              and np.linalg.norm(_reject(f.point_scene - base, n)) < 1e-6 * frame.length_m]
    height = float(np.mean([n @ (p - base) for p in points])) if points else 0.0
    return base + height * n


# ---------------------------------------------------------------------------------------------
# Whole assembly


def group_pairs(constraints: Sequence[Constraint], features: Mapping[str, Feature]) -> dict[tuple[str, str], list[Constraint]]:
    """Constraints grouped by part pair ``(parent, child)``.

    The parent is the part of feature ``a`` of the pair's constraint with the smallest name, so
    the grouping does not depend on the order of ``constraints``.
    """
    by_pair: dict[frozenset, list[Constraint]] = {}
    for c in constraints:
        by_pair.setdefault(frozenset((features[c.a].part, features[c.b].part)), []).append(c)
    out = {}
    for group in by_pair.values():
        first = min(group, key=lambda c: c.name)
        parent, child = features[first.a].part, features[first.b].part
        out[(parent, child)] = sorted(group, key=lambda c: c.name)
    return dict(sorted(out.items()))


def analyze_constraints(
    constraints: Sequence[Constraint],
    features: Mapping[str, Feature],
    part2scene: Mapping[str, np.ndarray],
    tolerances: Tolerances = Tolerances(),
) -> list[JointResult]:
    """Validate ``constraints`` and analyse every part pair (sorted by parent, child)."""
    names = [c.name for c in constraints]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ConstraintError(f"constraint {duplicates[0]!r}: the name is used more than once")
    for c in constraints:
        validate_constraint(c, features)
    return [
        analyze_pair(parent, child, group, features, part2scene, tolerances)
        for (parent, child), group in group_pairs(constraints, features).items()
    ]


__all__ = [
    "CONSTRAINT_TYPES", "JOINT_TYPES", "OFFSET_TYPES", "TABLE_CLASSES",
    "Constraint", "Finding", "JointResult", "Limits", "Motion", "Residual", "Tolerances",
    "analyze_constraints", "analyze_pair", "classify", "constraint_motion", "constraint_residual",
    "constraint_rows", "group_pairs", "free_twists", "rank_of", "residuals", "solve_child_pose",
    "validate_constraint",
]
