"""Assembly relations for the constraint manager: tolerant loading and joints in the parent frame.

A scene or assembly file may hold one bad relation among many good ones. The constraint
manager must reject that one, say why, and keep serving the rest; ``load_relations`` does the
per-feature and per-constraint validation that makes this possible.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from virdas_ros.core.assembly import parse_assembly
from virdas_ros.core.yaml_file import read_yaml_file
from virdas_ros.core.dof import Constraint, JointResult
from virdas_ros.core.errors import ConstraintError, InputError, SceneError
from virdas_ros.core.features import Feature
from virdas_ros.core.geometry import pose_to_matrix


@dataclass
class Relations:
    """Features and constraints that passed validation, the parts' initial poses, and rejections.

    ``part2scene``: part name to its (4, 4) initial pose [m]. ``rejected``: one line per feature
    or constraint that was left out, naming it and saying why.
    """

    features: dict[str, Feature]
    constraints: dict[str, Constraint]
    part2scene: dict[str, np.ndarray]
    rejected: list[str] = field(default_factory=list)


def read_yaml_mapping(path: str | Path) -> dict:
    """The top-level mapping of a YAML file; SceneError for a missing file, malformed YAML or no mapping."""
    data = read_yaml_file(path)
    if not isinstance(data, Mapping):
        raise SceneError(f"{path}: expected a mapping at the top of the file")
    return dict(data)


def _part_poses(parts: object, source: str) -> dict[str, dict]:
    """Part poses from either schema: a scene's list of parts, or an assembly's name-to-pose map."""
    if parts is None:
        return {}
    if isinstance(parts, list):  # scene file (docs/scene-format.md): poses in metres
        poses = {}
        for index, part in enumerate(parts):
            if not isinstance(part, Mapping) or not isinstance(part.get("name"), str):
                raise SceneError(f"{source}: parts[{index}] has no name")
            pose = part.get("pose") or {}
            poses[part["name"]] = {k: pose[k] for k in ("position", "orientation") if k in pose}
        return poses
    if isinstance(parts, Mapping):
        return dict(parts)
    raise SceneError(f"{source}: 'parts' must be a list (scene) or a mapping (assembly)")


def load_relations(path: str | Path) -> Relations:
    """Load the features and constraints of a scene or assembly file, one relation at a time.

    A malformed file or part pose raises SceneError (nothing can be served then); a bad
    feature or constraint is left out and named in ``rejected``, together with every
    constraint that uses a rejected feature.
    """
    data = read_yaml_mapping(path)
    source = str(path)
    poses = _part_poses(data.get("parts"), source)
    base = parse_assembly({"parts": poses or None}, source)
    features_raw = data.get("features") or {}
    constraints_raw = data.get("constraints") or {}
    if not isinstance(features_raw, Mapping) or not isinstance(constraints_raw, Mapping):
        raise SceneError(f"{source}: 'features' and 'constraints' must be mappings keyed by name")
    relations = Relations({}, {}, dict(base.part2scene))
    for name, body in features_raw.items():
        try:
            parsed = parse_assembly({"parts": poses or None, "features": {name: body}}, source)
            relations.features.update(parsed.features)
        except (SceneError, ConstraintError, InputError) as error:
            relations.rejected.append(str(error))
    for name, body in constraints_raw.items():
        try:
            used = _used_features(body, features_raw)
            rejected = [f for f in used if f not in relations.features]
            if rejected:
                raise ConstraintError(f"{source}: constraint {name!r}: its feature {rejected[0]!r} was rejected")
            parsed = parse_assembly({"parts": poses or None, "features": used, "constraints": {name: body}}, source)
            relations.constraints.update(parsed.constraints)
        except (SceneError, ConstraintError, InputError) as error:
            relations.rejected.append(str(error))
    for feature in relations.features.values():
        relations.part2scene.setdefault(feature.part, np.eye(4))
    return relations


def _used_features(body: object, features_raw: Mapping) -> dict:
    if not isinstance(body, Mapping):
        return {}
    return {key: features_raw[key] for key in (body.get("a"), body.get("b")) if isinstance(key, str) and key in features_raw}


@dataclass(frozen=True)
class JointInParent:
    """A joint's geometry in the parent part's frame [m, unit vectors]; None where it does not apply."""

    axis_point: np.ndarray | None
    axis_direction: np.ndarray | None
    plane_point: np.ndarray | None
    plane_normal: np.ndarray | None
    center: np.ndarray | None
    child2parent_position_m: np.ndarray
    child2parent_quaternion_xyzw: np.ndarray


def joint_in_parent_frame(result: JointResult) -> JointInParent:
    """Express a JointResult's scene-frame geometry in its parent's frame.

    The parent pose used is the one of the analysis: ``child2scene @ inv(child2parent)``.
    """
    parent2scene = result.child2scene @ np.linalg.inv(result.child2parent)
    scene2parent = np.linalg.inv(parent2scene)

    def point(p):
        return None if p is None else scene2parent[:3, :3] @ np.asarray(p) + scene2parent[:3, 3]

    def direction(d):
        return None if d is None else scene2parent[:3, :3] @ np.asarray(d)

    return JointInParent(
        axis_point=point(result.axis_point_scene),
        axis_direction=direction(result.axis_direction_scene),
        plane_point=point(result.plane_point_scene),
        plane_normal=direction(result.plane_normal_scene),
        center=point(result.center_scene),
        child2parent_position_m=result.child2parent[:3, 3].copy(),
        child2parent_quaternion_xyzw=Rotation.from_matrix(result.child2parent[:3, :3]).as_quat(),
    )


def pose_matrix(position_m, quaternion_xyzw) -> np.ndarray:
    """(4, 4) pose from a position (3,) [m] and a quaternion (4,) xyzw; InputError if malformed."""
    return pose_to_matrix(position_m, quaternion_xyzw)


SCENE_ONLY_KEYS = ("format", "name", "description", "units", "gravity_m_s2", "timestep_s", "ground", "defaults", "joints")


def load_assembly_or_scene(path: str | Path):
    """An Assembly from an assembly file, or from the assembly sections of a scene file.

    A scene (docs/scene-format.md: a list of parts with poses, plus physics keys) is reduced to
    its part poses, features and constraints; an assembly file is read as it is, strictly.
    """
    from virdas_ros.core.assembly import load_assembly

    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        data = None  # the assembly loader says what is wrong with the file, in its own words
    if not (isinstance(data, Mapping) and (isinstance(data.get("parts"), list)
                                           or any(key in data for key in SCENE_ONLY_KEYS))):
        return load_assembly(path)
    poses = _part_poses(data.get("parts"), str(path))
    return parse_assembly({"parts": poses or None, "features": data.get("features"),
                           "constraints": data.get("constraints")}, str(path))
