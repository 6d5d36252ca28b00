"""Geometric features (point, axis, plane) of parts, poses, and boundary checks for them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError

FeatureKind = Literal["point", "axis", "plane"]
FEATURE_KINDS: tuple[str, ...] = ("point", "axis", "plane")

# A direction shorter than this (before normalisation) is treated as zero length.
MIN_DIRECTION_NORM = 1e-12


def as_vector3(value: ArrayLike, what: str) -> np.ndarray:
    """Return ``value`` as a finite float array of shape (3,), or raise InputError naming ``what``."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise InputError(f"{what}: expected 3 numbers, got {value!r}") from error
    if array.shape != (3,):
        raise InputError(f"{what}: expected shape (3,), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{what}: expected finite numbers, got {array.tolist()}")
    return array


def as_unit3(value: ArrayLike, what: str) -> np.ndarray:
    """Return ``value`` normalised to unit length, shape (3,); zero length raises InputError."""
    array = as_vector3(value, what)
    norm = float(np.linalg.norm(array))
    if norm < MIN_DIRECTION_NORM:
        raise InputError(f"{what}: expected a non-zero direction, got zero length {array.tolist()}")
    return array / norm


def pose_to_matrix(position_m: ArrayLike, quaternion_xyzw: ArrayLike, what: str = "pose") -> np.ndarray:
    """Return the 4x4 homogeneous transform of a position (3,), metres, and a quaternion (4,), xyzw.

    The quaternion is normalised; a zero-length or non-finite quaternion raises InputError.
    """
    position = as_vector3(position_m, f"{what} position")
    try:
        quaternion = np.asarray(quaternion_xyzw, dtype=float)
    except (TypeError, ValueError) as error:
        raise InputError(f"{what} orientation: expected 4 numbers [qx, qy, qz, qw], got {quaternion_xyzw!r}") from error
    if quaternion.shape != (4,):
        raise InputError(f"{what} orientation: expected shape (4,) [qx, qy, qz, qw], got shape {quaternion.shape}")
    if not np.all(np.isfinite(quaternion)):
        raise InputError(f"{what} orientation: expected finite numbers, got {quaternion.tolist()}")
    if np.linalg.norm(quaternion) < MIN_DIRECTION_NORM:
        raise InputError(f"{what} orientation: expected a non-zero quaternion, got {quaternion.tolist()}")
    part2scene = np.eye(4)
    part2scene[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    part2scene[:3, 3] = position
    return part2scene


def as_transform(value: ArrayLike, what: str = "pose") -> np.ndarray:
    """Return ``value`` as a checked 4x4 rigid transform (rotation orthonormal, last row 0 0 0 1).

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


@dataclass(frozen=True)
class Feature:
    """A named feature of a part, in the part frame.

    ``point_part`` (3,), metres: the point, a point on the axis, or a point on the plane.
    ``direction_part`` (3,), unit: the axis direction or the plane's outward normal; None for points.
    ``capture_radius_m``: the feature's extent for capture, metres (None: unbounded). Planes and
    axes are infinite in the DOF analysis, but a face or a hole has a size: a constraint on this
    feature is captured only while the other feature's point lies within this radius of this
    feature's point, measured in the plane (plane), along the axis (axis) or in space (point).
    """

    name: str
    part: str
    kind: FeatureKind
    point_part: np.ndarray
    direction_part: np.ndarray | None = None
    capture_radius_m: float | None = None

    @staticmethod
    def make(name: str, part: str, kind: str, point: ArrayLike, direction: ArrayLike | None = None,
             capture_radius_m: float | None = None) -> Feature:
        """Build a checked Feature; raise InputError naming the feature on bad geometry."""
        if kind not in FEATURE_KINDS:
            raise InputError(f"feature {name!r}: unknown kind {kind!r}; expected one of {', '.join(FEATURE_KINDS)}")
        if capture_radius_m is not None:
            capture_radius_m = float(capture_radius_m)
            if not (np.isfinite(capture_radius_m) and capture_radius_m > 0):
                raise InputError(f"feature {name!r}: capture_radius must be a positive number of metres, "
                                 f"got {capture_radius_m}")
        point_part = as_vector3(point, f"feature {name!r} point")
        if kind == "point":
            if direction is not None:
                raise InputError(f"feature {name!r}: a point has no direction")
            return Feature(name, part, "point", point_part, None, capture_radius_m)
        label = "direction" if kind == "axis" else "normal"
        if direction is None:
            raise InputError(f"feature {name!r}: {'an axis' if kind == 'axis' else 'a plane'} needs a {label}")
        return Feature(name, part, kind, point_part, as_unit3(direction, f"feature {name!r} {label}"), capture_radius_m)

    def in_scene(self, part2scene: np.ndarray) -> SceneFeature:
        """Return this feature expressed in the scene frame; ``part2scene`` is (4, 4)."""
        point_scene = part2scene[:3, :3] @ self.point_part + part2scene[:3, 3]
        direction_scene = None if self.direction_part is None else part2scene[:3, :3] @ self.direction_part
        return SceneFeature(self.name, self.part, self.kind, point_scene, direction_scene)


@dataclass(frozen=True)
class SceneFeature:
    """A feature in the scene frame: ``point_scene`` (3,) metres, ``direction_scene`` (3,) unit or None."""

    name: str
    part: str
    kind: FeatureKind
    point_scene: np.ndarray
    direction_scene: np.ndarray | None


def feature_reach_m(feature: SceneFeature, other: SceneFeature) -> float:
    """How far ``other``'s point lies from ``feature``'s point, in ``feature``'s own geometry [m]:
    in the plane for a plane, along the axis for an axis, in space for a point."""
    offset = other.point_scene - feature.point_scene
    if feature.kind == "plane":
        return float(np.linalg.norm(offset - offset.dot(feature.direction_scene) * feature.direction_scene))
    if feature.kind == "axis":
        return float(abs(offset.dot(feature.direction_scene)))
    return float(np.linalg.norm(offset))
