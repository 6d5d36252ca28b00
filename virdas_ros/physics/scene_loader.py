"""Scene loading with meshes: trimesh reads OBJ/STL, mass properties come from the mesh when absent."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from virdas_ros.core.errors import SceneError
from virdas_ros.core.scene import PartSpec, SceneSpec, load_scene_spec

# Mesh volumes below this [m^3] are treated as degenerate.
MIN_VOLUME_M3 = 1e-15


@dataclass(frozen=True)
class LoadedPart:
    """A part ready for an engine: the spec, its mesh in the part frame [m], mass properties.

    ``mass_kg`` (0 for fixed parts without a mass), ``com_part_m`` (3,) [m] in the part
    frame, ``inertia_kg_m2`` (3, 3) about the COM in part-frame axes.
    """

    spec: PartSpec
    mesh: trimesh.Trimesh
    mass_kg: float
    com_part_m: np.ndarray
    inertia_kg_m2: np.ndarray

    @property
    def name(self) -> str:
        return self.spec.name


@dataclass(frozen=True)
class LoadedScene:
    """A scene with every part's mesh loaded."""

    spec: SceneSpec
    parts: tuple[LoadedPart, ...]

    def part(self, name: str) -> LoadedPart:
        for part in self.parts:
            if part.name == name:
                return part
        raise SceneError(f"{self.spec.source}: no part named {name!r}")


def load_mesh(path: Path, scale_m: float, what: str) -> trimesh.Trimesh:
    """Read one mesh file and scale it to metres; unreadable or empty meshes raise SceneError naming ``what``."""
    if not path.is_file():
        raise SceneError(f"{what}: mesh file {str(path)!r} does not exist")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=True)
    except Exception as error:  # trimesh raises many types for corrupt files
        raise SceneError(f"{what}: mesh file {str(path)!r} cannot be read: {error}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) < 4 or len(loaded.vertices) < 4:
        raise SceneError(f"{what}: mesh file {str(path)!r} holds no usable triangle mesh "
                         f"(expected at least 4 vertices and 4 faces)")
    if not np.all(np.isfinite(loaded.vertices)):
        raise SceneError(f"{what}: mesh file {str(path)!r} has non-finite vertex coordinates")
    mesh = loaded.copy()
    mesh.apply_scale(scale_m)
    return mesh


def mass_properties(spec: PartSpec, mesh: trimesh.Trimesh) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass [kg], COM (3,) [m] and inertia (3, 3) [kg m^2] of a part: given values first, else the mesh's."""
    what = f"part {spec.name!r}"
    need_mesh = spec.com_part_m is None or spec.inertia_kg_m2 is None or spec.mass_kg is None
    volume = float(mesh.volume) if need_mesh else 0.0
    if need_mesh and (not mesh.is_volume or volume < MIN_VOLUME_M3):
        if spec.fixed and spec.mass_kg is None:
            return 0.0, np.asarray(mesh.centroid, dtype=float), np.eye(3)
        raise SceneError(f"{what}: mesh {str(spec.mesh_path)!r} is not a closed volume (volume {volume:.3g} m^3); "
                         f"give com, mass_kg and inertia_kg_m2 explicitly or close the mesh")
    if spec.mass_kg is not None:
        mass_kg = spec.mass_kg
    elif spec.density_kg_m3 is not None:
        mass_kg = spec.density_kg_m3 * volume
    else:
        mass_kg = 0.0  # fixed part without a mass: static
    com = spec.com_part_m if spec.com_part_m is not None else np.asarray(mesh.center_mass, dtype=float)
    if spec.inertia_kg_m2 is not None:
        inertia = spec.inertia_kg_m2
    elif mass_kg > 0:
        unit_density = mesh.copy()
        unit_density.density = mass_kg / volume
        inertia = np.asarray(unit_density.moment_inertia, dtype=float)  # about the mesh COM, part axes
        if spec.com_part_m is not None:  # parallel-axis shift to the given COM
            offset = com - np.asarray(mesh.center_mass)
            inertia = inertia + mass_kg * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    else:
        inertia = np.eye(3)
    if not np.all(np.isfinite(inertia)):
        raise SceneError(f"{what}: the inertia from the mesh is not finite")
    return float(mass_kg), np.asarray(com, dtype=float), np.asarray(inertia, dtype=float)


def load_part(spec: PartSpec) -> LoadedPart:
    mesh = load_mesh(spec.mesh_path, spec.mesh_scale, f"part {spec.name!r}")
    for index, piece in enumerate(spec.collision.mesh_paths):
        load_mesh(piece, spec.mesh_scale, f"part {spec.name!r} collision mesh {index}")
    mass_kg, com, inertia = mass_properties(spec, mesh)
    return LoadedPart(spec, mesh, mass_kg, com, inertia)


def load_scene(path: str | Path) -> LoadedScene:
    """Read, validate and load a scene file with all its meshes; errors are SceneErrors naming the culprit."""
    spec = load_scene_spec(path)
    return LoadedScene(spec, tuple(load_part(part) for part in spec.parts))


def load_scene_from_spec(spec: SceneSpec) -> LoadedScene:
    return LoadedScene(spec, tuple(load_part(part) for part in spec.parts))
