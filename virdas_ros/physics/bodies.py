"""PyBullet bodies of loaded parts: collision shapes in the principal-inertia frame, mass properties."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import SceneError
from virdas_ros.physics.scene_loader import LoadedPart

# Friction coefficient standing for "infinite friction" (friction model 1).
INFINITE_FRICTION = 1e3


@dataclass
class Body:
    """One part in PyBullet. PyBullet's base frame is the part's principal-inertia frame.

    ``principal2part`` (4, 4): principal frame in the part (mesh) frame, origin at the COM.
    ``inverse_mass_per_kg`` 0 for fixed parts; ``inverse_inertia_principal`` (3,) [1/(kg m^2)].
    """

    name: str
    body_id: int
    fixed: bool
    mass_kg: float
    inverse_mass_per_kg: float
    inverse_inertia_principal: np.ndarray
    principal2part: np.ndarray
    part2principal: np.ndarray
    com_part_m: np.ndarray
    size_m: float  # bounding-sphere diameter of the mesh [m], a length scale
    collision_shape: str


def principal_frame(com_part_m: np.ndarray, inertia_kg_m2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """principal2part (4, 4) and principal moments (3,) [kg m^2] of an inertia tensor about the COM."""
    moments, axes = np.linalg.eigh(inertia_kg_m2)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    principal2part = np.eye(4)
    principal2part[:3, :3] = axes
    principal2part[:3, 3] = com_part_m
    return principal2part, moments


def _quaternion(rotation: np.ndarray) -> list[float]:
    return Rotation.from_matrix(rotation).as_quat().tolist()


def _collision_shape(client: int, part: LoadedPart, part2principal: np.ndarray) -> tuple[int, str]:
    """Create the part's collision shape with its frame expressed in the principal frame."""
    spec = part.spec.collision
    mesh = part.mesh
    lower, upper = mesh.bounds
    rotation = part2principal[:3, :3]
    translation = part2principal[:3, 3]

    def frame(center_part: np.ndarray, orientation_part: np.ndarray | None = None) -> dict:
        if orientation_part is None:
            orientation_part = np.eye(3)
        return {"collisionFramePosition": (rotation @ center_part + translation).tolist(),
                "collisionFrameOrientation": _quaternion(rotation @ orientation_part)}

    center = spec.center_m if spec.center_m is not None else 0.5 * (lower + upper)
    if spec.shape == "none":
        return -1, "none"
    if spec.shape == "hull":
        vertices = (mesh.convex_hull.vertices @ rotation.T + translation).tolist()
        return pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=vertices, physicsClientId=client), "hull"
    if spec.shape == "mesh":
        vertices = (mesh.vertices @ rotation.T + translation).tolist()
        indices = mesh.faces.reshape(-1).astype(int).tolist()
        return pybullet.createCollisionShape(pybullet.GEOM_MESH, vertices=vertices, indices=indices,
                                             physicsClientId=client), "mesh"
    if spec.shape == "box":
        size = spec.size_m if spec.size_m is not None else (upper - lower)
        return pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(0.5 * size).tolist(),
                                             physicsClientId=client, **frame(center)), "box"
    if spec.shape == "cylinder":
        radius = spec.radius_m if spec.radius_m is not None else 0.5 * max(upper[0] - lower[0], upper[1] - lower[1])
        height = spec.height_m if spec.height_m is not None else upper[2] - lower[2]
        return pybullet.createCollisionShape(pybullet.GEOM_CYLINDER, radius=radius, height=height,
                                             physicsClientId=client, **frame(center)), "cylinder"
    if spec.shape == "sphere":
        radius = spec.radius_m if spec.radius_m is not None else 0.5 * float(np.max(upper - lower))
        return pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=radius, physicsClientId=client,
                                             **frame(center)), "sphere"
    if spec.shape == "compound":
        types, half_extents, positions, orientations, files, scales = [], [], [], [], [], []
        for box in spec.boxes:
            placed = frame(box.piece2part[:3, 3], box.piece2part[:3, :3])
            types.append(pybullet.GEOM_BOX)
            half_extents.append((0.5 * box.size_m).tolist())
            positions.append(placed["collisionFramePosition"])
            orientations.append(placed["collisionFrameOrientation"])
            files.append("")
            scales.append([1.0, 1.0, 1.0])
        for path in spec.mesh_paths:
            placed = frame(np.zeros(3))
            types.append(pybullet.GEOM_MESH)
            half_extents.append([0.0, 0.0, 0.0])
            positions.append(placed["collisionFramePosition"])
            orientations.append(placed["collisionFrameOrientation"])
            files.append(str(path))
            scales.append([part.spec.mesh_scale] * 3)
        shape = pybullet.createCollisionShapeArray(
            shapeTypes=types, halfExtents=half_extents, fileNames=files, meshScales=scales,
            collisionFramePositions=positions, collisionFrameOrientations=orientations, physicsClientId=client)
        return shape, f"compound({len(types)})"
    raise SceneError(f"part {part.name!r}: collision shape {spec.shape!r} is not supported")


def create_body(client: int, part: LoadedPart, collision_override: str | None = None) -> Body:
    """Create the PyBullet body of a loaded part at its initial pose; fixed parts are static (mass 0).

    ``collision_override`` (e.g. "mesh" or "hull") replaces the scene's collision shape, for benchmarks.
    """
    if collision_override is not None:
        from dataclasses import replace

        part = LoadedPart(replace(part.spec, collision=replace(part.spec.collision, shape=collision_override)),
                          part.mesh, part.mass_kg, part.com_part_m, part.inertia_kg_m2)
    principal2part, moments = principal_frame(part.com_part_m, part.inertia_kg_m2)
    part2principal = np.linalg.inv(principal2part)
    shape, shape_name = _collision_shape(client, part, part2principal)
    if shape < 0 and part.spec.collision.shape != "none":
        raise SceneError(f"part {part.name!r}: PyBullet could not build its collision shape {part.spec.collision.shape!r}")
    principal2world = part.spec.part2world @ principal2part
    dynamic = not part.spec.fixed and part.mass_kg > 0
    mass = part.mass_kg if dynamic else 0.0
    body_id = pybullet.createMultiBody(
        baseMass=mass, baseCollisionShapeIndex=shape, baseVisualShapeIndex=-1,
        basePosition=principal2world[:3, 3].tolist(), baseOrientation=_quaternion(principal2world[:3, :3]),
        physicsClientId=client)
    spec = part.spec
    friction = {0: 0.0, 1: INFINITE_FRICTION, 2: spec.friction}[spec.friction_model]
    dynamics = {"lateralFriction": friction, "restitution": spec.restitution, "linearDamping": 0.0, "angularDamping": 0.0,
                "rollingFriction": spec.rolling_friction_m}
    if dynamic:
        dynamics["localInertiaDiagonal"] = np.maximum(moments, 1e-12).tolist()
    pybullet.changeDynamics(body_id, -1, physicsClientId=client, **dynamics)
    lower, upper = part.mesh.bounds
    return Body(
        name=part.name, body_id=body_id, fixed=not dynamic, mass_kg=mass,
        inverse_mass_per_kg=1.0 / mass if dynamic else 0.0,
        inverse_inertia_principal=(1.0 / np.maximum(moments, 1e-12)) if dynamic else np.zeros(3),
        principal2part=principal2part, part2principal=part2principal, com_part_m=part.com_part_m.copy(),
        size_m=float(np.linalg.norm(upper - lower)), collision_shape=shape_name,
    )
