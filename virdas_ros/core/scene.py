"""Scene files (YAML): schema validation into plain dataclasses, lengths converted to metres.

The format is documented in docs/scene-format.md. This module reads no meshes and imports no
physics: mass properties from meshes are filled in by ``virdas_ros.physics.scene_loader``.
Every problem raises SceneError with a message naming the file and the culprit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from virdas_ros.core.errors import ConstraintError, InputError, SceneError
from virdas_ros.core.geometry import pose_to_matrix
from virdas_ros.core.joint_motion import WORLD, JointDef
from virdas_ros.core.yaml_file import read_yaml_file, yaml_number, yaml_numbers

# Metres per unit of length.
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "um": 1e-6, "in": 0.0254}
FRICTION_MODELS: dict[str, int] = {"none": 0, "infinite": 1, "coulomb": 2}
COLLISION_SHAPES = ("hull", "box", "cylinder", "sphere", "compound", "mesh", "none")
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off")

TOP_KEYS = ("format", "name", "description", "units", "gravity_m_s2", "timestep_s", "ground", "defaults",
            "parts", "features", "constraints", "joints", "sleeping", "contact_pairs")
DEFAULT_KEYS = ("friction", "restitution", "friction_model", "max_assembly_force_n", "density_kg_m3", "rolling_friction_m")
PART_KEYS = ("name", "mesh", "units", "fixed", "mass_kg", "density_kg_m3", "com", "inertia_kg_m2",
             "friction", "restitution", "friction_model", "pose", "collision", "max_assembly_force_n", "color_rgba",
             "rolling_friction_m")
# Rolling resistance [m] (torque = this x normal force). Bullet's contact solver lets a round part
# lying on a surface roll faster and faster without it (energy gain; see docs/scene-format.md).
DEFAULT_ROLLING_FRICTION_M = 1.0e-4
POSE_KEYS = ("position", "orientation")
GROUND_KEYS = ("enabled", "height_m", "friction", "restitution")
COLLISION_KEYS = ("shape", "size", "center", "radius", "height", "boxes", "meshes")
BOX_KEYS = ("size", "position", "orientation")
SLEEPING_KEYS = ("enabled", "linear_m_s", "angular_rad_s", "after_s")
CONTACT_PAIR_KEYS = ("a", "b", "friction_model", "friction", "restitution", "collide")
JOINT_KEYS = ("name", "type", "parent", "child", "axis_point", "axis_direction", "plane_point", "plane_normal",
              "center", "translation_range_m", "rotation_range_rad")


@dataclass(frozen=True)
class BoxPiece:
    """One box of a compound collision shape: full edge lengths (3,) [m], pose piece2part (4, 4) [m]."""

    size_m: np.ndarray
    piece2part: np.ndarray


@dataclass(frozen=True)
class CollisionSpec:
    """The collision shape of a part, in the part frame [m].

    ``hull``: convex hull of the mesh; ``box``/``cylinder``/``sphere``: a primitive, its size
    taken from the mesh bounds when not given (cylinder axis along part z); ``compound``: boxes
    and/or convex mesh pieces; ``mesh``: the exact triangles (fixed parts only); ``none``.
    """

    shape: str = "hull"
    size_m: np.ndarray | None = None
    center_m: np.ndarray | None = None
    radius_m: float | None = None
    height_m: float | None = None
    boxes: tuple[BoxPiece, ...] = ()
    mesh_paths: tuple[Path, ...] = ()


@dataclass(frozen=True)
class PartSpec:
    """A part as the scene file gives it; None where the mesh must supply the value.

    ``mesh_scale``: metres per mesh-file unit. ``com_part_m`` (3,) [m] in the part frame;
    ``inertia_kg_m2`` (3, 3) about the COM, part-frame axes. ``part2world`` (4, 4) [m].
    """

    name: str
    mesh_path: Path
    mesh_scale: float
    fixed: bool
    mass_kg: float | None
    density_kg_m3: float | None
    com_part_m: np.ndarray | None
    inertia_kg_m2: np.ndarray | None
    friction: float
    restitution: float
    friction_model: int
    part2world: np.ndarray
    collision: CollisionSpec
    max_assembly_force_n: float | None
    color_rgba: tuple[float, float, float, float]
    rolling_friction_m: float = DEFAULT_ROLLING_FRICTION_M


@dataclass(frozen=True)
class GroundSpec:
    """A ground plane z = ``height_m`` [m] (it is the part named "world" of the joints)."""

    enabled: bool = True
    height_m: float = 0.0
    friction: float = 0.6
    restitution: float = 0.0


@dataclass(frozen=True)
class SleepSpec:
    """Idle parts asleep: a part (with the parts jointed to it) sleeps once its speed stays below
    ``linear_m_s`` [m/s] and its spin below ``angular_rad_s`` [rad/s] for ``after_s`` [s]."""

    enabled: bool = False
    linear_m_s: float = 5e-3
    angular_rad_s: float = 5e-2
    after_s: float = 0.5


@dataclass(frozen=True)
class ContactPairSpec:
    """Surface values of the contacts between parts ``a`` and ``b`` (either may be "world", the ground),
    overriding the parts' own: None where the parts' values combine as usual. ``collide`` false: the
    pair is never collision-checked."""

    a: str
    b: str
    friction_model: int | None = None
    friction: float | None = None
    restitution: float | None = None
    collide: bool = True


@dataclass(frozen=True)
class SceneSpec:
    """A validated scene. ``features``/``constraints``: the assembly-schema sections, unchanged."""

    name: str
    source: str
    gravity_m_s2: np.ndarray
    timestep_s: float | None
    ground: GroundSpec
    parts: tuple[PartSpec, ...]
    features: Mapping = field(default_factory=dict)
    constraints: Mapping = field(default_factory=dict)
    joints: tuple[JointDef, ...] = ()
    max_assembly_force_n: float | None = None
    sleeping: SleepSpec = SleepSpec()
    contact_pairs: tuple[ContactPairSpec, ...] = ()

    def part(self, name: str) -> PartSpec:
        for part in self.parts:
            if part.name == name:
                return part
        raise SceneError(f"{self.source}: no part named {name!r}; parts are {', '.join(p.name for p in self.parts)}")

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(part.name for part in self.parts)


def read_scene_file(path: str | Path) -> tuple[dict, Path]:
    """Read a scene YAML file into a mapping; a missing file or malformed YAML raises SceneError."""
    path = Path(path)
    data = read_yaml_file(path, "scene file")
    if not isinstance(data, Mapping):
        raise SceneError(f"{path}: expected a mapping at the top of the scene file, got {_type_name(data)}")
    return dict(data), path


def load_scene_spec(path: str | Path) -> SceneSpec:
    """Read and validate a scene file (no meshes are read); mesh paths are resolved against its folder."""
    data, path = read_scene_file(path)
    return parse_scene(data, source=str(path), base_dir=path.parent)


def parse_scene(data: Mapping, source: str = "scene", base_dir: str | Path = ".") -> SceneSpec:
    """Validate already-loaded scene data; every error message starts with ``source``."""
    try:
        return _parse_scene(data, source, Path(base_dir))
    except SceneError as error:
        raise SceneError(f"{source}: {error}") from None
    except (InputError, ConstraintError) as error:
        raise SceneError(f"{source}: {error}") from None


def _type_name(value: object) -> str:
    return {list: "a list", str: "a string", type(None): "nothing", dict: "a mapping"}.get(type(value), type(value).__name__)


def _mapping(value: object, what: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise SceneError(f"{what}: expected a mapping, got {_type_name(value)}")
    return value


def _known(value: Mapping, allowed: tuple[str, ...], what: str) -> None:
    unknown = [key for key in value if key not in allowed]
    if unknown:
        raise SceneError(f"{what}: unknown key {unknown[0]!r}; expected one of {', '.join(allowed)}")


def _number(value: object, what: str, *, positive: bool = False, non_negative: bool = False,
            unit_interval: bool = False) -> float:
    number = yaml_number(value, what)
    if positive and number <= 0:
        raise SceneError(f"{what}: expected a positive number, got {value!r}")
    if non_negative and number < 0:
        raise SceneError(f"{what}: expected a number >= 0, got {value!r}")
    if unit_interval and not 0.0 <= number <= 1.0:
        raise SceneError(f"{what}: expected a number in [0, 1], got {value!r}")
    return number


def _numbers(value: object, count: int, what: str) -> np.ndarray:
    return np.array(yaml_numbers(value, count, what))


def _length_unit(value: object, what: str) -> float:
    if not isinstance(value, str) or value not in LENGTH_UNITS:
        raise SceneError(f"{what}: unknown length unit {value!r}; expected one of {', '.join(LENGTH_UNITS)}")
    return LENGTH_UNITS[value]


def _friction_model(value: object, what: str) -> int:
    if isinstance(value, int) and not isinstance(value, bool) and value in FRICTION_MODELS.values():
        return int(value)
    if isinstance(value, str) and value in FRICTION_MODELS:
        return FRICTION_MODELS[value]
    raise SceneError(f"{what}: expected one of {', '.join(FRICTION_MODELS)} (or 0, 1, 2), got {value!r}")


def _pose(value: object, what: str) -> np.ndarray:
    if value is None:
        return np.eye(4)
    pose = _mapping(value, what)
    _known(pose, POSE_KEYS, what)
    position = _numbers(pose.get("position", [0.0, 0.0, 0.0]), 3, f"{what} position")
    orientation = _numbers(pose.get("orientation", [0.0, 0.0, 0.0, 1.0]), 4, f"{what} orientation (xyzw)")
    return pose_to_matrix(position, orientation, what)


def _parse_scene(data: Mapping, source: str, base_dir: Path) -> SceneSpec:
    top = _mapping(data, "the scene")
    _known(top, TOP_KEYS, "the scene")
    scene_scale = _length_unit(top.get("units", "m"), "units")
    gravity = _numbers(top.get("gravity_m_s2", [0.0, 0.0, -9.81]), 3, "gravity_m_s2")
    timestep = top.get("timestep_s")
    timestep_s = None if timestep is None else _number(timestep, "timestep_s", positive=True)
    ground = _parse_ground(top.get("ground"))
    defaults = _mapping(top.get("defaults") or {}, "defaults")
    _known(defaults, DEFAULT_KEYS, "defaults")
    raw_parts = top.get("parts")
    if not isinstance(raw_parts, list) or not raw_parts:
        raise SceneError(f"parts: expected a non-empty list of parts, got {_type_name(raw_parts)}")
    parts: list[PartSpec] = []
    for index, raw in enumerate(raw_parts):
        part = _parse_part(raw, index, scene_scale, defaults, base_dir)
        if part.name in (p.name for p in parts):
            raise SceneError(f"part {part.name!r}: the name is used twice")
        parts.append(part)
    names = {part.name for part in parts}
    features = top.get("features") or {}
    constraints = top.get("constraints") or {}
    _check_assembly_sections(features, constraints, parts)
    joints = tuple(parse_joint(raw, index, names) for index, raw in enumerate(top.get("joints") or []))
    if len({joint.name for joint in joints}) != len(joints):
        raise SceneError("joints: joint names must be unique")
    default_force = defaults.get("max_assembly_force_n")
    sleeping = _parse_sleeping(top.get("sleeping"))
    contact_pairs = _parse_contact_pairs(top.get("contact_pairs"), names)
    return SceneSpec(
        name=str(top.get("name", Path(source).stem)), source=source, gravity_m_s2=gravity, timestep_s=timestep_s,
        ground=ground, parts=tuple(parts), features=features, constraints=constraints, joints=joints,
        max_assembly_force_n=(None if default_force is None
                              else _number(default_force, "defaults max_assembly_force_n", positive=True)),
        sleeping=sleeping, contact_pairs=contact_pairs,
    )


def _switch_section(value: object, what: str, allowed: tuple[str, ...]) -> tuple[bool, Mapping]:
    """A section written as ``true``/``false`` or as a mapping of ``allowed`` keys with an optional
    ``enabled`` (default true): whether it is on, and its mapping (empty for a plain true/false)."""
    if isinstance(value, bool):
        return value, {}
    body = _mapping(value, what)
    _known(body, allowed, what)
    enabled = body.get("enabled", True)
    if not isinstance(enabled, bool):
        raise SceneError(f"{what} enabled: expected true or false, got {enabled!r}")
    return enabled, body


def _parse_sleeping(value: object) -> SleepSpec:
    if value is None:
        return SleepSpec()  # off unless asked for
    enabled, body = _switch_section(value, "sleeping", SLEEPING_KEYS)
    default = SleepSpec()
    return SleepSpec(enabled,
                     _number(body.get("linear_m_s", default.linear_m_s), "sleeping linear_m_s", positive=True),
                     _number(body.get("angular_rad_s", default.angular_rad_s), "sleeping angular_rad_s", positive=True),
                     _number(body.get("after_s", default.after_s), "sleeping after_s", positive=True))


def _parse_contact_pairs(value: object, part_names: set[str]) -> tuple[ContactPairSpec, ...]:
    if value is None:
        return ()
    if not isinstance(value, list):
        raise SceneError(f"contact_pairs: expected a list of pairs, got {_type_name(value)}")
    pairs: list[ContactPairSpec] = []
    seen: dict[frozenset, int] = {}
    for index, raw in enumerate(value):
        what = f"contact_pairs[{index}]"
        body = _mapping(raw, what)
        _known(body, CONTACT_PAIR_KEYS, what)
        for key in ("a", "b"):
            name = body.get(key)
            if not isinstance(name, str) or (name != WORLD and name not in part_names):
                raise SceneError(f"{what}: unknown part {key}: {name!r}; "
                                 f"parts are {', '.join(sorted(part_names))} (or {WORLD!r})")
        a, b = body["a"], body["b"]
        if a == b:
            raise SceneError(f"{what}: a and b are both {a!r}; a pair needs two parts")
        pair = frozenset((a, b))
        if pair in seen:
            raise SceneError(f"{what}: the pair {a!r}, {b!r} is given twice (also contact_pairs[{seen[pair]}])")
        seen[pair] = index
        collide = body.get("collide", True)
        if not isinstance(collide, bool):
            raise SceneError(f"{what} collide: expected true or false, got {collide!r}")
        model = None if body.get("friction_model") is None else _friction_model(body["friction_model"], f"{what} friction_model")
        friction = None if body.get("friction") is None else _number(body["friction"], f"{what} friction", non_negative=True)
        restitution = None if body.get("restitution") is None else _number(body["restitution"], f"{what} restitution",
                                                                            unit_interval=True)
        if friction is not None and model in (0, 1):
            raise SceneError(f"{what}: a friction coefficient is for the coulomb model only, "
                             f"not {'none' if model == 0 else 'infinite'}")
        if collide and model is None and friction is None and restitution is None:
            raise SceneError(f"{what}: give friction_model, friction, restitution or collide: false")
        if friction is not None and model is None:
            model = FRICTION_MODELS["coulomb"]
        if model == FRICTION_MODELS["coulomb"] and friction is None:
            raise SceneError(f"{what}: the coulomb model needs a friction coefficient")
        pairs.append(ContactPairSpec(a, b, model, friction, restitution, collide))
    return tuple(pairs)


def _parse_ground(value: object) -> GroundSpec:
    if value is None:
        return GroundSpec()  # on unless switched off
    enabled, ground = _switch_section(value, "ground", GROUND_KEYS)
    return GroundSpec(
        enabled=enabled,
        height_m=_number(ground.get("height_m", 0.0), "ground height_m"),
        friction=_number(ground.get("friction", 0.6), "ground friction", non_negative=True),
        restitution=_number(ground.get("restitution", 0.0), "ground restitution", unit_interval=True),
    )


def _parse_part(raw: object, index: int, scene_scale: float, defaults: Mapping, base_dir: Path) -> PartSpec:
    body = _mapping(raw, f"parts[{index}]")
    name = body.get("name")
    if not isinstance(name, str) or not name or name == WORLD:
        raise SceneError(f"parts[{index}]: expected a name (a non-empty string other than {WORLD!r}), got {name!r}")
    what = f"part {name!r}"
    _known(body, PART_KEYS, what)
    mesh = body.get("mesh")
    if not isinstance(mesh, str) or not mesh:
        raise SceneError(f"{what}: expected 'mesh: <file>', got {mesh!r}")
    mesh_path = (base_dir / mesh) if not Path(mesh).is_absolute() else Path(mesh)
    if mesh_path.suffix.lower() not in MESH_SUFFIXES:
        raise SceneError(f"{what}: mesh {mesh!r} has an unsupported suffix; expected one of {', '.join(MESH_SUFFIXES)}")
    scale = _length_unit(body["units"], f"{what} units") if "units" in body else scene_scale
    fixed = body.get("fixed", False)
    if not isinstance(fixed, bool):
        raise SceneError(f"{what} fixed: expected true or false, got {fixed!r}")
    mass = body.get("mass_kg")
    density = body.get("density_kg_m3", None if mass is not None else defaults.get("density_kg_m3"))
    mass_kg = None if mass is None else _number(mass, f"{what} mass_kg", positive=True)
    density_kg_m3 = None if density is None else _number(density, f"{what} density_kg_m3", positive=True)
    if mass is not None and "density_kg_m3" in body:
        raise SceneError(f"{what}: give mass_kg or density_kg_m3, not both")
    if not fixed and mass_kg is None and density_kg_m3 is None:
        raise SceneError(f"{what}: a free part needs mass_kg or density_kg_m3")
    com = None if body.get("com") is None else _numbers(body["com"], 3, f"{what} com") * scale
    inertia = None if body.get("inertia_kg_m2") is None else _inertia(body["inertia_kg_m2"], what)
    friction = _number(body.get("friction", defaults.get("friction", 0.5)), f"{what} friction", non_negative=True)
    restitution = _number(body.get("restitution", defaults.get("restitution", 0.0)), f"{what} restitution", unit_interval=True)
    friction_model = _friction_model(body.get("friction_model", defaults.get("friction_model", "coulomb")),
                                     f"{what} friction_model")
    force = body.get("max_assembly_force_n", defaults.get("max_assembly_force_n"))
    max_force = None if force is None else _number(force, f"{what} max_assembly_force_n", positive=True)
    color = body.get("color_rgba", [0.7, 0.7, 0.75, 1.0])
    red, green, blue, alpha = (float(c) for c in _numbers(color, 4, f"{what} color_rgba"))
    color_rgba = (red, green, blue, alpha)
    collision = _parse_collision(body.get("collision"), what, scale, fixed, base_dir)
    rolling_friction_m = _number(body.get("rolling_friction_m", defaults.get("rolling_friction_m", DEFAULT_ROLLING_FRICTION_M)),
                                 f"{what} rolling_friction_m", non_negative=True)
    return PartSpec(name, mesh_path, scale, fixed, mass_kg, density_kg_m3, com, inertia, friction, restitution,
                    friction_model, _pose(body.get("pose"), f"{what} pose"), collision, max_force, color_rgba,
                    rolling_friction_m)


def _inertia(value: object, what: str) -> np.ndarray:
    """[ixx, iyy, izz, ixy, ixz, iyz] (kg m^2, about the COM, part axes) to a (3, 3) SPD tensor."""
    ixx, iyy, izz, ixy, ixz, iyz = _numbers(value, 6, f"{what} inertia_kg_m2 [ixx, iyy, izz, ixy, ixz, iyz]")
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    eigenvalues = np.linalg.eigvalsh(tensor)
    if eigenvalues[0] <= 0:
        raise SceneError(f"{what} inertia_kg_m2: the tensor is not positive definite (eigenvalues {eigenvalues.tolist()})")
    a, b, c = eigenvalues
    if c > a + b + 1e-12 * c:
        raise SceneError(f"{what} inertia_kg_m2: principal moments {eigenvalues.tolist()} violate the triangle inequality")
    return tensor


def _parse_collision(value: object, what: str, scale: float, fixed: bool, base_dir: Path) -> CollisionSpec:
    if value is None:
        return CollisionSpec()
    if isinstance(value, str):
        value = {"shape": value}
    body = _mapping(value, f"{what} collision")
    _known(body, COLLISION_KEYS, f"{what} collision")
    shape = body.get("shape", "hull")
    if shape not in COLLISION_SHAPES:
        raise SceneError(f"{what} collision shape: expected one of {', '.join(COLLISION_SHAPES)}, got {shape!r}")
    if shape == "mesh" and not fixed:
        raise SceneError(f"{what} collision shape 'mesh' (exact triangles) is only for fixed parts; use hull or compound")
    where = f"{what} collision"
    size = None if body.get("size") is None else _numbers(body["size"], 3, f"{where} size") * scale
    center = None if body.get("center") is None else _numbers(body["center"], 3, f"{where} center") * scale
    radius = None if body.get("radius") is None else _number(body["radius"], f"{where} radius", positive=True) * scale
    height = None if body.get("height") is None else _number(body["height"], f"{where} height", positive=True) * scale
    boxes: list[BoxPiece] = []
    for index, raw in enumerate(body.get("boxes") or []):
        box = _mapping(raw, f"{where} boxes[{index}]")
        _known(box, BOX_KEYS, f"{where} boxes[{index}]")
        box_size = _numbers(box.get("size"), 3, f"{where} boxes[{index}] size") * scale
        if np.any(box_size <= 0):
            raise SceneError(f"{where} boxes[{index}] size: expected positive edge lengths, got {box_size.tolist()}")
        position = _numbers(box.get("position", [0, 0, 0]), 3, f"{where} boxes[{index}] position") * scale
        orientation = _numbers(box.get("orientation", [0, 0, 0, 1]), 4, f"{where} boxes[{index}] orientation")
        boxes.append(BoxPiece(box_size, pose_to_matrix(position, orientation, f"{where} boxes[{index}]")))
    raw_meshes = body.get("meshes") or []
    if not isinstance(raw_meshes, list):
        raise SceneError(f"{where} meshes: expected a list of mesh files, got {_type_name(raw_meshes)}")
    for index, piece in enumerate(raw_meshes):
        if not isinstance(piece, str) or Path(piece).suffix.lower() not in MESH_SUFFIXES:
            raise SceneError(f"{where} meshes[{index}]: expected a mesh file ({', '.join(MESH_SUFFIXES)}), got {piece!r}")
    meshes = tuple((base_dir / m) for m in raw_meshes)
    if shape == "compound" and not boxes and not meshes:
        raise SceneError(f"{where}: a compound shape needs boxes or meshes")
    return CollisionSpec(shape, size, center, radius, height, tuple(boxes), meshes)


def _check_assembly_sections(features: object, constraints: object, parts: list[PartSpec]) -> None:
    """Validate ``features`` and ``constraints`` with the constraint manager's own loader."""
    from scipy.spatial.transform import Rotation

    try:
        from virdas_ros.core.assembly import parse_assembly  # the assembly schema's owner
    except ImportError:  # pragma: no cover - the loader is another module's; check the shape only
        _mapping(features, "features")
        _mapping(constraints, "constraints")
        return
    poses = {}
    for part in parts:
        orientation = Rotation.from_matrix(part.part2world[:3, :3]).as_quat().tolist()
        poses[part.name] = {"position": part.part2world[:3, 3].tolist(), "orientation": orientation}
    try:
        parse_assembly({"parts": poses, "features": features or None, "constraints": constraints or None}, "assembly sections")
    except ConstraintError as error:
        raise SceneError(str(error)) from None


def parse_joint(raw: object, index: int, part_names: set[str]) -> JointDef:
    """One entry of a scene's `joints:` list as a JointDef; SceneError or InputError naming the joint."""
    body = _mapping(raw, f"joints[{index}]")
    name = body.get("name", f"joint_{index}")
    what = f"joint {name!r}"
    _known(body, JOINT_KEYS, what)
    for key in ("parent", "child"):
        value = body.get(key)
        if not isinstance(value, str) or (value != WORLD and value not in part_names):
            raise SceneError(f"{what}: unknown {key} part {value!r}; parts are {', '.join(sorted(part_names))} (or {WORLD!r})")

    def vector(key: str):
        return None if body.get(key) is None else _numbers(body[key], 3, f"{what} {key}")

    def pair(key: str):
        return None if body.get(key) is None else tuple(_numbers(body[key], 2, f"{what} {key}"))

    return JointDef.make(
        str(name), body.get("type"), body["parent"], body["child"],
        axis_point_m=vector("axis_point"), axis_direction=vector("axis_direction"),
        plane_point_m=vector("plane_point"), plane_normal=vector("plane_normal"), center_m=vector("center"),
        translation_range_m=pair("translation_range_m"), rotation_range_rad=pair("rotation_range_rad"),
    )
