"""STEP file to scene: parts with B-rep mass properties, meshes, features, suggested relations and collision shapes.

``import_step(step, scene)`` reads the STEP file, writes one mesh per part (and the convex
pieces of concave parts) into ``meshes/<scene name>/`` beside the scene, and the scene YAML
(docs/scene-format.md). Nothing here imports rclpy; bad input raises CadError, one line.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from virdas_ros.cad.brep import SolidAnalysis, analyze_solid
from virdas_ros.cad.collision import DEFAULT_SECTORS, CollisionChoice, choose_collision, piece_mesh
from virdas_ros.cad.occ import MM_TO_M, read_step
from virdas_ros.cad.suggest import SuggestSettings, suggest_relations
from virdas_ros.core.errors import CadError, VirdasError
from virdas_ros.core.scene import LENGTH_UNITS

RELATION_MODES = ("all", "none")
PALETTE = ((0.55, 0.6, 0.7, 1.0), (0.85, 0.55, 0.2, 1.0), (0.2, 0.5, 0.8, 1.0), (0.3, 0.7, 0.3, 1.0),
           (0.8, 0.3, 0.2, 1.0), (0.6, 0.3, 0.7, 1.0))


@dataclass(frozen=True)
class ImportSettings:
    """Options of ``virdas scene from-step``.

    ``density_kg_m3``: for parts without STEP material data. ``units``: length unit of the
    written meshes and part geometry. ``relations``: ``all`` or ``none``. ``fixed``: part names
    made fixed (static). ``lead_in_m``: a hole's insert is captured this far beyond its ends.
    ``sectors``: half-planes per hole for the convex pieces of concave parts.
    """

    density_kg_m3: float = 7850.0
    units: str = "mm"
    relations: str = "all"
    fixed: tuple[str, ...] = ()
    lead_in_m: float = 0.02
    sectors: int = DEFAULT_SECTORS
    suggest: SuggestSettings = SuggestSettings()
    ground: bool = True


@dataclass
class ImportedPart:
    """One part of the import: its STEP entity, B-rep analysis, pose [m], mass and collision choice."""

    name: str
    entity: str
    analysis: SolidAnalysis
    part2world: np.ndarray
    density_kg_m3: float
    density_source: str
    collision: CollisionChoice
    fixed: bool

    @property
    def mass_kg(self) -> float:
        return self.density_kg_m3 * self.analysis.volume_m3

    @property
    def inertia_kg_m2(self) -> np.ndarray:
        return self.density_kg_m3 * self.analysis.inertia_per_density_m5


@dataclass
class StepImport:
    """The result: parts, the scene mapping that was written, and where."""

    source: Path
    parts: list[ImportedPart]
    scene: dict
    scene_path: Path | None = None
    mesh_paths: list[Path] = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"{self.source}: {len(self.parts)} part(s)"]
        for part in self.parts:
            counts = ", ".join(f"{n} {k}" for k, n in sorted(part.analysis.face_counts().items()))
            features = ", ".join(f.name for f in part.analysis.features)
            lines.append(f"  {part.name}: faces {counts}; mass {part.mass_kg:.6g} kg ({part.density_source}); "
                         f"collision {part.collision.method}; features {features or 'none'}")
        constraints = self.scene.get("constraints") or {}
        lines.append(f"  suggested relations: {', '.join(constraints) or 'none'}")
        if self.scene_path is not None:
            lines.append(f"  wrote {self.scene_path} and {len(self.mesh_paths)} mesh file(s)")
        return "\n".join(lines)


def _check_settings(settings: ImportSettings) -> None:
    if settings.units not in LENGTH_UNITS:
        raise CadError(f"--units: expected one of {', '.join(LENGTH_UNITS)}, got {settings.units!r}")
    if not (np.isfinite(settings.density_kg_m3) and settings.density_kg_m3 > 0):
        raise CadError(f"--density: expected a positive number of kg/m^3, got {settings.density_kg_m3}")
    if settings.relations not in RELATION_MODES:
        raise CadError(f"--relations: expected one of {', '.join(RELATION_MODES)}, got {settings.relations!r}")
    if not (np.isfinite(settings.lead_in_m) and settings.lead_in_m >= 0):
        raise CadError(f"lead-in: expected a length >= 0 m, got {settings.lead_in_m}")
    if settings.sectors < 3:
        raise CadError(f"sectors: expected at least 3 half-planes per hole, got {settings.sectors}")


def analyze_step(step_path: str | Path, settings: ImportSettings = ImportSettings(),
                 isolated: bool = True) -> list[ImportedPart]:
    """Read a STEP file and analyse every solid (no files written); CadError for unusable input.

    ``isolated``: do the work in a forked child process. Open CASCADE's STEP translator can
    crash (a segmentation fault) on some malformed files; in a child that is a CadError
    instead of the end of the caller. The results (numpy arrays, meshes) come back pickled.
    """
    _check_settings(settings)
    step_path = Path(step_path)
    if isolated and "fork" in multiprocessing.get_all_start_methods():
        return _in_child(step_path, settings)
    return _analyze_step(step_path, settings)


def _in_child(step_path: Path, settings: ImportSettings) -> list[ImportedPart]:
    context = multiprocessing.get_context("fork")
    receiver, sender = context.Pipe(duplex=False)
    child = context.Process(target=_child_main, args=(sender, step_path, settings), daemon=True)
    child.start()
    sender.close()
    try:
        kind, payload = receiver.recv()
    except EOFError:
        child.join()
        raise CadError(f"{step_path}: Open CASCADE crashed reading the file (exit code {child.exitcode}); "
                       f"the STEP data is malformed") from None
    finally:
        receiver.close()
    child.join()
    if kind == "error":
        raise CadError(payload)
    return payload


def _child_main(sender, step_path: Path, settings: ImportSettings) -> None:
    import faulthandler

    faulthandler.disable()  # a crash here is reported by the parent in one line, not as a dump
    result: tuple[str, list[ImportedPart] | str]
    try:
        result = ("parts", _analyze_step(step_path, settings))
    except VirdasError as error:
        result = ("error", str(error))
    except Exception as error:  # noqa: BLE001 - reported to the parent as one line
        result = ("error", f"{step_path}: the import failed: {type(error).__name__}: {error}".splitlines()[0])
    sender.send(result)
    sender.close()


def _analyze_step(step_path: Path, settings: ImportSettings) -> list[ImportedPart]:
    solids = read_step(step_path)
    names = _unique_names([s.name for s in solids])
    unknown = sorted(set(settings.fixed) - set(names))
    if unknown:
        raise CadError(f"{step_path}: --fixed names no part {unknown[0]!r}; parts are {', '.join(names)}")
    parts = []
    for solid, name in zip(solids, names):
        try:
            analysis = analyze_solid(solid.shape, name, settings.lead_in_m)
            collision = choose_collision(solid.shape, analysis, LENGTH_UNITS[settings.units], settings.sectors)
        except VirdasError:
            raise
        except Exception as error:  # Open CASCADE's failures on odd geometry: name the solid, no traceback
            raise CadError(f"{step_path}: {solid.entity}: the B-rep could not be analysed: "
                           f"{type(error).__name__}: {str(error).splitlines()[0] if str(error) else 'no message'}") from None
        part2world = solid.part2world_mm.copy()
        part2world[:3, 3] *= MM_TO_M
        density, source = ((solid.density_kg_m3, "STEP material") if solid.density_kg_m3 is not None
                           else (settings.density_kg_m3, "--density"))
        parts.append(ImportedPart(name, solid.entity, analysis, part2world, density, source, collision,
                                  name in settings.fixed))
    return parts


def _unique_names(names: list[str]) -> list[str]:
    """Scene part names: the STEP names made safe (no 'world', no spaces) and unique."""
    out: list[str] = []
    for name in names:
        base = "".join(c if c.isalnum() or c in "_-" else "_" for c in name).strip("_") or "part"
        if base == "world":
            base = "world_part"
        candidate, count = base, 1
        while candidate in out:
            count += 1
            candidate = f"{base}_{count}"
        out.append(candidate)
    return out


def import_step(step_path: str | Path, scene_path: str | Path | None,
                settings: ImportSettings = ImportSettings()) -> StepImport:
    """Import a STEP file; write the scene and its meshes when ``scene_path`` is given."""
    step_path = Path(step_path)
    parts = analyze_step(step_path, settings)
    unit_m = LENGTH_UNITS[settings.units]
    name = Path(scene_path).stem if scene_path is not None else step_path.stem
    mesh_dir = f"meshes/{name}"
    scene_parts, features, mesh_files = [], {}, {}
    for index, part in enumerate(parts):
        mesh_files[f"{mesh_dir}/{part.name}.obj"] = part.analysis.mesh
        entry: dict[str, object] = {"name": part.name, "mesh": f"{mesh_dir}/{part.name}.obj"}
        if part.fixed:
            entry["fixed"] = True
        entry["mass_kg"] = _num(part.mass_kg)
        entry["com"] = [_num(round(v / unit_m, 9)) for v in part.analysis.com_m]  # round-off below 1 nm dropped
        inertia = part.inertia_kg_m2.copy()
        inertia[np.abs(inertia) < 1e-12 * np.max(np.abs(np.diag(inertia)))] = 0.0  # round-off products
        entry["inertia_kg_m2"] = [_num(inertia[0, 0]), _num(inertia[1, 1]), _num(inertia[2, 2]),
                                  _num(inertia[0, 1]), _num(inertia[0, 2]), _num(inertia[1, 2])]
        entry["pose"] = _pose(part.part2world)
        collision = dict(part.collision.entry)
        if part.collision.pieces_m:
            pieces = []
            for k, points in enumerate(part.collision.pieces_m):
                relative = f"{mesh_dir}/{part.name}_piece{k + 1:02d}.obj"
                mesh_files[relative] = piece_mesh(points)
                pieces.append(relative)
            collision["meshes"] = pieces
        entry["collision"] = collision
        entry["color_rgba"] = list(PALETTE[index % len(PALETTE)])
        scene_parts.append(entry)
        for feature in part.analysis.features:
            features[feature.name] = _feature_entry(feature)
    constraints = {}
    if settings.relations == "all":
        constraints = suggest_relations({p.name: p.analysis.features for p in parts},
                                        {p.name: p.part2world for p in parts}, settings.suggest)
    scene = {
        "format": "virdas-scene/1",
        "name": name,
        "description": f"Imported from {step_path.name}: {', '.join(p.name for p in parts)}.",
        "units": settings.units,
        "gravity_m_s2": [0.0, 0.0, -9.81],
        "timestep_s": 0.001,
        "ground": {"enabled": settings.ground, "height_m": 0.0},
        "defaults": {"friction": 0.3, "restitution": 0.0, "friction_model": "coulomb", "max_assembly_force_n": 20.0},
        "parts": scene_parts,
        "features": features,
        "constraints": constraints,
    }
    result = StepImport(step_path, parts, scene)
    if scene_path is not None:
        scene_path = Path(scene_path)
        base = scene_path.parent
        try:
            for relative, mesh in mesh_files.items():
                target = base / relative
                target.parent.mkdir(parents=True, exist_ok=True)
                scaled = mesh.copy()
                scaled.apply_scale(1.0 / unit_m)
                scaled.export(str(target), file_type="obj", include_normals=False, include_color=False,
                              include_texture=False)
                result.mesh_paths.append(target)
            scene_path.write_text(_header(result, settings) + yaml.safe_dump(scene, sort_keys=False,
                                  default_flow_style=None, width=120), encoding="utf-8")
        except OSError as error:
            raise CadError(f"{scene_path}: cannot write the scene or its meshes: {error.strerror or error}") from None
        result.scene_path = scene_path
    return result


def _num(value: float) -> float:
    return float(f"{float(value):.12g}") + 0.0


def _pose(part2world: np.ndarray) -> dict:
    quaternion = Rotation.from_matrix(part2world[:3, :3]).as_quat()
    return {"position": [_num(v) for v in part2world[:3, 3]], "orientation": [_num(q) for q in quaternion]}


def _feature_entry(feature) -> dict:
    entry: dict = {"part": feature.part}
    point = [_num(v) for v in feature.point]
    if feature.kind == "plane":
        entry["plane"] = {"point": point, "normal": [_num(v) for v in feature.direction]}
    elif feature.kind == "axis":
        entry["axis"] = {"point": point, "direction": [_num(v) for v in feature.direction]}
    else:
        entry["point"] = point
    if feature.capture_radius_m is not None:
        entry["capture_radius"] = _num(feature.capture_radius_m)
    if feature.radius_m is not None:
        entry["radius"] = _num(feature.radius_m)
    if feature.role != "face":
        entry["role"] = feature.role
    return entry


def _header(result: StepImport, settings: ImportSettings) -> str:
    lines = [f"Scene imported from {result.source.name} by `virdas scene from-step` "
             f"(--density {settings.density_kg_m3:g} --units {settings.units} --relations {settings.relations}).",
             "Features come from the B-rep faces; constraints are suggestions: keep, delete or mark them weak.",
             "Per part: faces, mass source, collision shape and why:"]
    for part in result.parts:
        counts = ", ".join(f"{n} {k}" for k, n in sorted(part.analysis.face_counts().items()))
        lines.append(f"  {part.name} ({part.entity}): {counts}; density from {part.density_source}; "
                     f"collision {part.collision.method}: {part.collision.reason}"
                     + (f"; hull overfill {part.collision.overfill_rel:.2%}, hole sag {part.collision.hole_sag_m * 1e3:.3f} mm"
                        if part.collision.pieces_m else ""))
    return "".join(f"# {line}\n" for line in lines)
