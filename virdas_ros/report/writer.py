"""Write a session report: markdown timeline, PNG plots, and headless renders of the assembly."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from virdas_ros.report.session import SessionData  # noqa: E402

BAND_NAMES = {0: "not evaluated", 1: "below", 2: "in", 3: "above", 4: "wrong direction"}
TIMELINE_KINDS = ("captured", "joint_formed", "joint_changed", "joint_removed", "released", "conflict",
                  "redundant", "grasped", "ungrasped", "hard_to_assemble", "wrong_direction", "rollback",
                  "rejected_input", "behind_real_time", "interference")


def plot_stiffness(session: SessionData, path: Path) -> Path | None:
    """Assembly force, spring stiffness and displacement ratio of every held part over time."""
    if not session.stiffness:
        return None
    figure, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for part, series in sorted(session.stiffness.items()):
        axes[0].plot(series.time_s, series.force_n, label=part)
        axes[1].plot(series.time_s, series.force_stiffness_n_per_m, label=f"{part} Cf")
        axes[2].plot(series.time_s, series.displacement_ratio, ".", markersize=2, label=part)
    for event in session.events:
        if event.kind == "hard_to_assemble":
            axes[0].axvline(event.time_s, color="red", alpha=0.3)
    axes[0].set_ylabel("assembly force [N]")
    axes[1].set_ylabel("stiffness Cf [N/m]")
    axes[1].set_yscale("log")
    axes[2].axhspan(0.8, 1.1, color="green", alpha=0.15, label="band [0.8, 1.1]")
    axes[2].set_ylabel("beta / alpha")
    axes[2].set_ylim(-0.5, 2.0)
    axes[2].set_xlabel("session time [s]")
    for axis in axes:
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper right", fontsize=8)
    figure.suptitle("Assembly force, stiffness and displacement ratio")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def plot_trajectories(session: SessionData, path: Path) -> Path | None:
    """Part and hand positions over time, one panel per axis."""
    if session.part_time_s.size == 0:
        return None
    figure, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for part, positions in sorted(session.part_positions_m.items()):
        if np.ptp(np.nan_to_num(positions), axis=0).max() < 1e-6:
            continue  # parts that never moved would only clutter the plot
        for axis_index, axis in enumerate(axes):
            axis.plot(session.part_time_s, positions[:, axis_index], label=part)
    if session.hand_time_s.size:
        for axis_index, axis in enumerate(axes):
            axis.plot(session.hand_time_s, session.hand_positions_m[:, axis_index], "k--", linewidth=0.8, label="hand")
    for axis, name in zip(axes, "xyz"):
        axis.set_ylabel(f"{name} [m]")
        axis.grid(True, alpha=0.3)
        axis.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("session time [s]")
    figure.suptitle("Part and hand positions (scene frame)")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
    return path


def render_assembly(meshes: dict[str, tuple[np.ndarray, np.ndarray, tuple]], poses: dict, path: Path,
                    title: str) -> Path:
    """Render part meshes at the given poses, headless, with matplotlib's 3-D projection.

    ``meshes``: part name to (vertices (n, 3) [m] in the part frame, faces (m, 3), rgba).
    ``poses``: part name to (position (3,), quaternion (4,) xyzw) in the scene frame.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    from mpl_toolkits.mplot3d.axes3d import Axes3D

    figure = plt.figure(figsize=(6, 6))
    axis = figure.add_subplot(projection="3d")
    if not isinstance(axis, Axes3D):
        raise TypeError(f"matplotlib gave a {type(axis).__name__} for a 3-D projection")
    all_points = []
    for name, (vertices, faces, rgba) in meshes.items():
        position, quaternion = poses.get(name, (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])))
        if not np.all(np.isfinite(position)):
            continue
        world = Rotation.from_quat(quaternion).apply(vertices) + position
        all_points.append(world)
        collection = Poly3DCollection(world[faces], facecolor=rgba, edgecolor=(0, 0, 0, 0.08), linewidths=0.2)
        axis.add_collection3d(collection)
    if all_points:
        points = np.vstack(all_points)
        centre = (points.max(axis=0) + points.min(axis=0)) / 2
        radius = max(float((points.max(axis=0) - points.min(axis=0)).max()) / 2, 1e-3)
        for setter, c in zip((axis.set_xlim, axis.set_ylim, axis.set_zlim), centre):
            setter(c - radius, c + radius)
    axis.set_xlabel("x [m]")
    axis.set_ylabel("y [m]")
    axis.set_zlabel("z [m]")
    axis.view_init(elev=25, azim=-60)
    axis.set_title(title, fontsize=10)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path


def load_scene_meshes(scene_path: Path, max_faces: int = 3000) -> dict[str, tuple[np.ndarray, np.ndarray, tuple]]:
    """Each part's mesh in metres in its part frame, decimated for plotting if it is large."""
    import trimesh

    from virdas_ros.core.scene import load_scene_spec

    spec = load_scene_spec(scene_path)
    meshes = {}
    for part in spec.parts:
        mesh = trimesh.load(part.mesh_path, force="mesh")
        if not isinstance(mesh, trimesh.Trimesh):
            raise TypeError(f"{part.mesh_path}: trimesh read a {type(mesh).__name__}, not one mesh")
        vertices = np.asarray(mesh.vertices) * part.mesh_scale
        faces = np.asarray(mesh.faces)
        if len(faces) > max_faces:
            faces = faces[:: math.ceil(len(faces) / max_faces)]
        meshes[part.name] = (vertices, faces, tuple(part.color_rgba))
    return meshes


def key_moments(session: SessionData) -> list[tuple[float, str]]:
    """Start, the first grasp, every joint formed or changed, and the end."""
    moments = [(0.0, "start")]
    grasps = [e for e in session.events if e.kind == "grasped"]
    if grasps:
        moments.append((grasps[0].time_s, f"first grasp: {', '.join(grasps[0].parts)}"))
    for event in session.events:
        if event.kind in ("joint_formed", "joint_changed"):
            moments.append((event.time_s, f"{event.joint_type}: {' -> '.join(event.parts)}"))
    moments.append((session.duration_s, "end"))
    return moments[:12]


def write_report(session: SessionData, out_dir: Path, scene_path: Path | None = None,
                 summary: dict | None = None) -> Path:
    """Write report.md with plots and renders into ``out_dir``; returns the report's path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = [f"# Assembly session report: {session.path.name}", ""]
    if summary:
        lines += ["| | |", "|---|---|"] + [f"| {key} | {value} |" for key, value in summary.items()] + [""]
    factor = session.real_time_factor
    behind = [e.value for e in session.events if e.kind == "behind_real_time" and math.isfinite(e.value)]
    lines += [f"Clock: {session.clock}. Real-time factor reached: "
              + (f"{factor:.3f}" if math.isfinite(factor) else "unknown (fewer than two part states)")
              + " (simulated time of the `/parts/states` stamps over their log-time span)"
              + (f"; the physics reported falling behind real time, down to {min(behind):.2f}." if behind else "."), ""]
    lines += [f"Duration {session.duration_s:.2f} s. Messages per topic:", "", "| topic | messages |", "|---|---|"]
    lines += [f"| `{topic}` | {count} |" for topic, count in sorted(session.topic_counts.items())] + [""]

    lines += ["## Timeline", "", "| t [s] | event | parts | constraints | joint | message |", "|---|---|---|---|---|---|"]
    for event in session.events:
        if event.kind in TIMELINE_KINDS:
            lines.append(f"| {event.time_s:.3f} | {event.kind} | {', '.join(event.parts)} | "
                         f"{', '.join(event.constraints)} | {event.joint_type} | {event.message.replace('|', '/')} |")
    lines.append("")

    lines += ["## Joints", ""]
    if session.joint_timeline:
        final = session.joint_timeline[-1][1]
        lines += [f"Joints at the end: {', '.join(f'{name} ({kind})' for name, kind in final) or 'none'}.", ""]
    else:
        lines += ["No joint specs were recorded.", ""]

    lines += ["## Assembly force and stiffness", ""]
    if session.stiffness:
        lines += ["| part | peak force [N] | final Cf [N/m] | final Cs [N m/rad] | time in band [%] | clamp active [%] |",
                  "|---|---|---|---|---|---|"]
        for part, series in sorted(session.stiffness.items()):
            evaluated = series.band != 0
            in_band = 100.0 * np.mean(series.band[evaluated] == 2) if evaluated.any() else float("nan")
            lines.append(f"| {part} | {np.nanmax(series.force_n):.3g} | {series.force_stiffness_n_per_m[-1]:.4g} | "
                         f"{series.torque_stiffness_nm_per_rad[-1]:.4g} | {in_band:.0f} | "
                         f"{100.0 * series.clamp_active.mean():.0f} |")
        lines.append("")
    else:
        lines += ["No part was held.", ""]
    warnings = [e for e in session.events if e.kind == "hard_to_assemble"]
    lines += ["## Difficulty warnings", ""]
    lines += [f"- t = {e.time_s:.3f} s: {', '.join(e.parts)}: {e.message}" for e in warnings] or ["None."]
    lines.append("")

    lines += ["## Plots", ""]
    for plot in (plot_stiffness(session, out_dir / "force_stiffness.png"),
                 plot_trajectories(session, out_dir / "trajectories.png")):
        if plot is not None:
            lines += [f"![{plot.stem}]({plot.name})", ""]

    if scene_path is not None and session.part_time_s.size:
        lines += ["## The assembly at key moments", ""]
        meshes = load_scene_meshes(scene_path)
        for index, (time_s, label) in enumerate(key_moments(session)):
            image = render_assembly(meshes, session.pose_at(time_s), out_dir / f"render_{index:02d}.png",
                                    f"t = {time_s:.2f} s: {label}")
            lines += [f"![{label}]({image.name})", ""]
    report = out_dir / "report.md"
    report.write_text("\n".join(lines), encoding="utf-8")
    return report
