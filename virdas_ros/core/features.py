"""Geometric features (point, axis, plane) of parts and where they lie in the scene."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from virdas_ros.core.errors import ConstraintError, InputError
from virdas_ros.core.geometry import as_unit3, as_vector3

FeatureKind = Literal["point", "axis", "plane"]
FEATURE_KINDS: tuple[str, ...] = ("point", "axis", "plane")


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
        line_or_plane: FeatureKind = "axis" if kind == "axis" else "plane"
        return Feature(name, part, line_or_plane, point_part, as_unit3(direction, f"feature {name!r} {label}"),
                       capture_radius_m)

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

    @property
    def direction(self) -> np.ndarray:
        """``direction_scene`` of an axis or a plane; ConstraintError for a point, which has none."""
        if self.direction_scene is None:
            raise ConstraintError(f"feature {self.name!r} of part {self.part!r} is a point: it has no direction")
        return self.direction_scene


def feature_reach_m(feature: SceneFeature, other: SceneFeature) -> float:
    """How far ``other``'s point lies from ``feature``'s point, in ``feature``'s own geometry [m]:
    in the plane for a plane, along the axis for an axis, in space for a point."""
    offset = other.point_scene - feature.point_scene
    if feature.kind == "plane":
        return float(np.linalg.norm(offset - offset.dot(feature.direction_scene) * feature.direction_scene))
    if feature.kind == "axis":
        return float(abs(offset.dot(feature.direction_scene)))
    return float(np.linalg.norm(offset))
