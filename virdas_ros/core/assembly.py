"""Assembly files (YAML: parts, features, constraints): loading and validation at the boundary.

The schema is documented in docs/assembly-schema.md. Every problem raises a SceneError (file,
parts, features) or a ConstraintError (constraints) whose message names the culprit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from virdas_ros.core.dof import Constraint, JointResult, Limits, Tolerances, analyze_constraints, validate_constraint
from virdas_ros.core.errors import ConstraintError, InputError, SceneError
from virdas_ros.core.features import Feature
from virdas_ros.core.geometry import pose_to_matrix
from virdas_ros.core.yaml_file import read_yaml_file, yaml_number, yaml_numbers

TOP_KEYS = ("parts", "features", "constraints")
PART_KEYS = ("position", "orientation")
FEATURE_KINDS = ("point", "axis", "plane")
CONSTRAINT_KEYS = ("type", "a", "b", "name", "offset", "weak", "limits")
LIMIT_KEYS = ("rotation", "translation")
# Informational feature keys (written by `virdas scene from-step`), checked but not analysed:
# the radius of the cylinder or sphere a feature was read from [m], and whether it is a hole or a pin.
INFO_KEYS = ("radius", "role")
FEATURE_ROLES = ("hole", "pin", "ball", "socket")


@dataclass(frozen=True)
class Assembly:
    """A validated assembly: part poses (4, 4) part2scene, features by name, constraints by name."""

    part2scene: dict[str, np.ndarray]
    features: dict[str, Feature]
    constraints: dict[str, Constraint]

    def analyze(self, tolerances: Tolerances = Tolerances()) -> list[JointResult]:
        """The joint of every constrained part pair, sorted by (parent, child)."""
        return analyze_constraints(list(self.constraints.values()), self.features, self.part2scene, tolerances)


def load_assembly(path: str | Path) -> Assembly:
    """Read and validate an assembly YAML file; a missing file or bad YAML raises SceneError."""
    return parse_assembly(read_yaml_file(path), str(path))


def parse_assembly(data: object, source: str = "assembly") -> Assembly:
    """Validate already-loaded YAML data (a mapping) into an Assembly; errors name ``source``."""
    try:
        return _parse(data)
    except (SceneError, ConstraintError) as error:
        raise type(error)(f"{source}: {error}") from None
    except InputError as error:
        raise SceneError(f"{source}: {error}") from None


def _parse(data: object) -> Assembly:
    if data is None:
        data = {}
    top = _mapping(data, "the file", SceneError)
    _known_keys(top, TOP_KEYS, "the file", SceneError)
    parts_given = "parts" in top and top["parts"] is not None
    part2scene = _parse_parts(top.get("parts"))
    features = _parse_features(top.get("features"), part2scene if parts_given else None)
    for feature in features.values():
        part2scene.setdefault(feature.part, np.eye(4))
    constraints = _parse_constraints(top.get("constraints"))
    for constraint in constraints.values():
        validate_constraint(constraint, features)
    return Assembly(part2scene, features, constraints)


def _mapping(value: object, what: str, error: type[Exception]) -> Mapping:
    if not isinstance(value, Mapping):
        raise error(f"{what}: expected a mapping, got {_type_name(value)}")
    for key in value:
        if not isinstance(key, str):
            raise error(f"{what}: names must be strings, got {key!r}")
    return value


def _known_keys(value: Mapping, allowed: tuple[str, ...], what: str, error: type[Exception]) -> None:
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise error(f"{what}: unknown key {unknown[0]!r}; expected {', '.join(allowed)}")


def _type_name(value: object) -> str:
    return {list: "a list", str: "a string", type(None): "nothing"}.get(type(value), type(value).__name__)


def _parse_parts(value: object) -> dict[str, np.ndarray]:
    if value is None:
        return {}
    parts = _mapping(value, "parts", SceneError)
    return {name: _parse_pose(pose, f"part {name!r}") for name, pose in parts.items()}


def _parse_pose(value: object, what: str) -> np.ndarray:
    if value is None:
        return np.eye(4)
    pose = _mapping(value, what, SceneError)
    _known_keys(pose, PART_KEYS, what, SceneError)
    position = yaml_numbers(pose.get("position", [0.0, 0.0, 0.0]), 3, f"{what} position", SceneError)
    orientation = yaml_numbers(pose.get("orientation", [0.0, 0.0, 0.0, 1.0]), 4, f"{what} orientation", SceneError)
    return pose_to_matrix(position, orientation, what)


def _parse_features(value: object, parts: dict[str, np.ndarray] | None) -> dict[str, Feature]:
    if value is None:
        return {}
    return {name: _parse_feature(name, body, parts) for name, body in _mapping(value, "features", SceneError).items()}


def _parse_feature(name: str, value: object, parts: dict[str, np.ndarray] | None) -> Feature:
    what = f"feature {name!r}"
    body = _mapping(value, what, SceneError)
    _known_keys(body, ("part", *FEATURE_KINDS, "capture_radius", *INFO_KEYS), what, SceneError)
    _check_info(body, what)
    radius = body.get("capture_radius")
    radius_m = None if radius is None else yaml_number(radius, f"{what} capture_radius", SceneError)
    part = body.get("part")
    if not isinstance(part, str) or not part:
        raise SceneError(f"{what}: expected 'part: <part name>', got {part!r}")
    if parts is not None and part not in parts:
        raise SceneError(f"{what}: unknown part {part!r}")
    kinds = [k for k in FEATURE_KINDS if k in body]
    if len(kinds) != 1:
        raise SceneError(f"{what}: expected exactly one of point, axis, plane, got {kinds or 'none'}")
    kind = kinds[0]
    if kind == "point":
        return Feature.make(name, part, "point", yaml_numbers(body["point"], 3, f"{what} point", SceneError),
                            capture_radius_m=radius_m)
    label = "direction" if kind == "axis" else "normal"
    geometry = _mapping(body[kind], f"{what} {kind}", SceneError)
    _known_keys(geometry, ("point", label), f"{what} {kind}", SceneError)
    for key in ("point", label):
        if key not in geometry:
            raise SceneError(f"{what} {kind}: missing {key!r}")
    point = yaml_numbers(geometry["point"], 3, f"{what} point", SceneError)
    direction = yaml_numbers(geometry[label], 3, f"{what} {label}", SceneError)
    return Feature.make(name, part, kind, point, direction, capture_radius_m=radius_m)


def _check_info(body: Mapping, what: str) -> None:
    if "radius" in body:
        radius = yaml_number(body["radius"], f"{what} radius", SceneError)
        if radius <= 0:
            raise SceneError(f"{what} radius: expected a positive number of metres, got {body['radius']!r}")
    if "role" in body and body["role"] not in FEATURE_ROLES:
        raise SceneError(f"{what} role: expected one of {', '.join(FEATURE_ROLES)}, got {body['role']!r}")


def _parse_constraints(value: object) -> dict[str, Constraint]:
    if value is None:
        return {}
    if isinstance(value, list):
        raise ConstraintError("constraints: expected a mapping from constraint name to constraint, got a list")
    items = _mapping(value, "constraints", ConstraintError)
    return {name: _parse_constraint(name, body) for name, body in items.items()}


def _parse_constraint(name: str, value: object) -> Constraint:
    what = f"constraint {name!r}"
    body = _mapping(value, what, ConstraintError)
    _known_keys(body, CONSTRAINT_KEYS, what, ConstraintError)
    if "name" in body and body["name"] != name:
        raise ConstraintError(f"{what}: 'name' {body['name']!r} differs from the key {name!r}")
    for key in ("type", "a", "b"):
        if not isinstance(body.get(key), str):
            placeholder = "type" if key == "type" else "feature name"
            raise ConstraintError(f"{what}: expected '{key}: <{placeholder}>', got {body.get(key)!r}")
    weak = body.get("weak", False)
    if not isinstance(weak, bool):
        raise ConstraintError(f"{what}: 'weak' must be true or false, got {weak!r}")
    offset = yaml_number(body.get("offset", 0.0), f"{what} offset", ConstraintError)
    limits = _parse_limits(body.get("limits"), what)
    return Constraint(name, body["type"], body["a"], body["b"], offset, weak, limits)


def _parse_limits(value: object, what: str) -> Limits | None:
    if value is None:
        return None
    body = _mapping(value, f"{what} limits", ConstraintError)
    _known_keys(body, LIMIT_KEYS, f"{what} limits", ConstraintError)
    pairs = {}
    for key in LIMIT_KEYS:
        if key in body:
            low, high = yaml_numbers(body[key], 2, f"{what} limits {key}", ConstraintError)
            if low > high:
                raise ConstraintError(f"{what} limits {key}: expected [min, max] with min <= max, got {[low, high]}")
            pairs[key] = (low, high)
    return Limits(rotation_rad=pairs.get("rotation"), translation_m=pairs.get("translation"))
