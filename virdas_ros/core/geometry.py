"""Geometric primitives: boundary validators, Pose, rigid transforms, twist order, span and null space.

Conventions, one each for the whole package:
- Quaternions are scipy's ``(x, y, z, w)``. A measured or transmitted quaternion (a message, a
  trajectory file, a controller input) goes through ``as_unit_quaternion``: within
  ``QUATERNION_NORM_TOLERANCE`` of norm 1 it is normalised, any other is rejected, because a
  scaled quaternion there means corrupt data. An authored rotation (a scene file, the view's
  gizmo) goes through ``authored_quaternion``: any non-zero scale is normalised, because an
  author writing ``[0, 0, 1, 1]`` for a quarter turn about z means exactly that rotation.
- Twists are ``(omega, v)``: angular velocity (rad/s) first, then the linear velocity (m/s) of
  the reference point, both in the frame named by the variable. The joint rows of
  ``joint_motion`` and ``dof`` act on this order, so a twist can be multiplied by them directly.
- Bases are orthonormal rows ``(k, n)``; ``null_space`` and ``row_span`` return rows.
"""

from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError

QUATERNION_NORM_TOLERANCE = 0.01
"""A quaternion whose norm is within this of 1 is normalised; any other is rejected. Loose enough
for quaternions printed with four decimals (files, YAML, hand-written scenes), tight enough that a
scaled or zero quaternion is caught."""

MIN_DIRECTION_NORM = 1e-12
"""A direction shorter than this (before normalisation) is treated as zero length."""

TWIST_ORDER = ("omega", "v")
"""The order of a (6,) twist: angular (rad/s), then linear (m/s)."""


# -- validators -----------------------------------------------------------------------------


def as_vector3(value: object, what: str) -> np.ndarray:
    """``value`` as a finite float array of shape (3,); InputError naming ``what`` otherwise."""
    return _as_finite(value, (3,), what, "3 numbers")


def as_unit3(value: object, what: str) -> np.ndarray:
    """``value`` (3,) normalised to unit length; a zero-length direction raises InputError."""
    array = as_vector3(value, what)
    norm = float(np.linalg.norm(array))
    if norm < MIN_DIRECTION_NORM:
        raise InputError(f"{what}: expected a non-zero direction, got zero length {array.tolist()}")
    return array / norm


def as_unit_quaternion(value: object, what: str) -> np.ndarray:
    """``value`` as a unit quaternion (4,), xyzw; normalised if ``| |q| - 1 | <= QUATERNION_NORM_TOLERANCE``."""
    quat, norm = _quaternion_and_norm(value, what)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise InputError(f"{what} quaternion must have norm 1 (within {QUATERNION_NORM_TOLERANCE}), "
                         f"got norm {norm:.6g}")
    return quat / norm


def authored_quaternion(value: object, what: str) -> np.ndarray:
    """An authored rotation ``value`` (4,), xyzw, of any non-zero scale, normalised to a unit quaternion."""
    quat, norm = _quaternion_and_norm(value, what)
    if norm < MIN_DIRECTION_NORM:
        raise InputError(f"{what}: expected a non-zero quaternion, got {quat.tolist()}")
    return quat / norm


def _quaternion_and_norm(value: object, what: str) -> tuple[np.ndarray, float]:
    try:
        quat = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} quaternion must be 4 numbers (x, y, z, w), got {value!r}") from exc
    if quat.shape != (4,):
        raise InputError(f"{what} quaternion must have shape (4,) in xyzw order, got {quat.shape}")
    if not np.isfinite(quat).all():
        raise InputError(f"{what} quaternion must be finite, got non-finite {quat.tolist()}")
    return quat, math.sqrt(float(quat.dot(quat)))  # np.linalg.norm's own formula, without its dispatch


def as_twist(value: object, what: str = "twist") -> np.ndarray:
    """``value`` as a finite (6,) twist in ``TWIST_ORDER``: angular (rad/s) then linear (m/s)."""
    return _as_finite(value, (6,), what, "6 numbers (angular rad/s, linear m/s)")


def _as_finite(value: object, shape: tuple[int, ...], what: str, expected: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be {expected}, got {value!r}") from exc
    if array.shape != shape:
        raise InputError(f"{what} must have shape {shape}, got {array.shape}")
    if not np.isfinite(array).all():  # the method: np.all's dispatch costs more than the test on a few numbers
        raise InputError(f"{what} must be finite, got non-finite {array.tolist()}")
    return array


# -- poses and transforms -------------------------------------------------------------------


@dataclass(frozen=True)
class Pose:
    """A frame in the world: ``position_m`` (3,) metres, ``quat_xyzw`` (4,) unit quaternion, scipy order."""

    position_m: np.ndarray
    quat_xyzw: np.ndarray

    @classmethod
    def from_arrays(cls, position_m: object, quat_xyzw: object, what: str = "pose") -> Pose:
        """Validated pose; raises InputError naming ``what`` for NaN, wrong shape or a non-unit quaternion."""
        return cls(as_vector3(position_m, f"{what} position_m"), as_unit_quaternion(quat_xyzw, what))

    def rotation(self) -> Rotation:
        """The orientation as a scipy Rotation (frame to world)."""
        return Rotation.from_quat(self.quat_xyzw)


def as_pose(value: object, what: str) -> Pose:
    """``value`` (a Pose or a ``(position_m, quat_xyzw)`` pair) as a validated Pose."""
    if isinstance(value, Pose):
        return Pose.from_arrays(value.position_m, value.quat_xyzw, what)
    if isinstance(value, tuple) and len(value) == 2:
        return Pose.from_arrays(value[0], value[1], what)
    raise InputError(f"{what} must be a Pose or a (position_m, quat_xyzw) pair, got {type(value).__name__}")


def pose_to_matrix(position_m: ArrayLike, quaternion_xyzw: ArrayLike, what: str = "pose") -> np.ndarray:
    """The 4x4 homogeneous transform of an authored position (3,), metres, and rotation (4,), xyzw.

    The quaternion is an authored one (``authored_quaternion``): any non-zero scale is normalised.
    """
    part2scene = np.eye(4)
    part2scene[:3, :3] = Rotation.from_quat(authored_quaternion(quaternion_xyzw, f"{what} orientation")).as_matrix()
    part2scene[:3, 3] = as_vector3(position_m, f"{what} position")
    return part2scene


def as_transform(value: ArrayLike, what: str = "pose") -> np.ndarray:
    """``value`` as a checked 4x4 rigid transform (rotation orthonormal, last row 0 0 0 1).

    Accepts a (4, 4) array or a pair ``(position_m (3,), quaternion_xyzw (4,))``.
    """
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return pose_to_matrix(value[0], value[1], what)
    try:
        matrix = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise InputError(f"{what}: expected a 4x4 transform or (position, quaternion_xyzw), got {value!r}") from error
    if matrix.shape != (4, 4):
        raise InputError(f"{what}: expected shape (4, 4), got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise InputError(f"{what}: expected finite numbers in the 4x4 transform")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise InputError(f"{what}: the 3x3 block is not a rotation matrix")
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"{what}: expected last row [0, 0, 0, 1], got {matrix[3].tolist()}")
    return matrix


# -- subspaces ------------------------------------------------------------------------------


def _rank(singular: np.ndarray, tolerance: float) -> int:
    """Singular values above ``tolerance`` times the largest (or times 1, if the largest is smaller)."""
    if singular.size == 0:
        return 0
    return int(np.sum(singular > tolerance * max(1.0, float(singular[0]))))


def null_space(rows: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """Orthonormal rows (k, n) spanning the vectors ``x`` with ``rows @ x = 0``, ``rows`` (m, n).

    A singular value counts as non-zero above ``tolerance * max(1, largest)``. No rows: the identity.
    """
    rows = np.asarray(rows, dtype=float)
    n = rows.shape[1] if rows.ndim == 2 else 6
    if rows.size == 0:
        return np.eye(n)
    _, singular, vt = np.linalg.svd(rows, full_matrices=True)
    return vt[_rank(singular, tolerance):]


def row_span(vectors: np.ndarray, tolerance: float = 1e-9) -> np.ndarray:
    """Orthonormal rows (r, n) spanning the rows of ``vectors`` (m, n); same rank rule as ``null_space``."""
    vectors = np.asarray(vectors, dtype=float)
    if vectors.size == 0:
        return np.zeros((0, vectors.shape[-1]))
    _, singular, vt = np.linalg.svd(vectors, full_matrices=False)
    return vt[:_rank(singular, tolerance)]


def unit_rows(rows: np.ndarray, min_norm: float = 1e-15) -> np.ndarray:
    """``rows`` (m, n) scaled to unit length, rows shorter than ``min_norm`` dropped."""
    norms = np.linalg.norm(rows, axis=1)
    keep = norms > min_norm
    return rows[keep] / norms[keep, None]
