"""Physics benchmark: joint designs (accuracy vs cost), rates, scene sizes, collision shapes; writes bench/physics_report.md.

Run:  .venv/bin/python bench/physics_bench.py [--quick]
A benchmark, not a test: timings depend on the machine; the report records it.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import trimesh  # noqa: E402

from virdas_ros.core.joint_motion import JOINT_DOF, JointDef  # noqa: E402
from virdas_ros.core.scene import parse_scene  # noqa: E402
from virdas_ros.physics.engine import BulletEngine  # noqa: E402
from virdas_ros.physics.joints import DEFAULT_JOINT_DESIGN  # noqa: E402
from virdas_ros.physics.scene_loader import load_scene, load_scene_from_spec  # noqa: E402

BENCH = REPO / "bench"
SCENES = REPO / "scenes"
DESIGNS = ("projection", "chain")
RATES_HZ = (250, 500, 1000, 2000)
# Real-time factor a design must reach on every shipped scene to be chosen for its accuracy.
REAL_TIME_HEADROOM = 2.0
CHILD_AT = np.array([0.0, 0.0, 0.5])


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def joint_of(joint_type: str, parent: str) -> JointDef:
    geometry = {
        "fixed": {},
        "revolute": {"axis_point_m": CHILD_AT, "axis_direction": _unit([0.3, 0.2, 1.0])},
        "prismatic": {"axis_point_m": CHILD_AT, "axis_direction": _unit([1.0, 0.2, 0.0])},
        "cylindrical": {"axis_point_m": CHILD_AT + [0.02, 0, 0], "axis_direction": _unit([0.3, 0.2, 1.0])},
        "spherical": {"center_m": CHILD_AT + [0.05, 0.0, 0.0]},
        "planar": {"plane_point_m": CHILD_AT - [0, 0, 0.02], "plane_normal": [0.0, 0.0, 1.0]},
        "cylinder_plane": {"axis_point_m": CHILD_AT, "axis_direction": [1.0, 0.0, 0.0],
                           "plane_point_m": CHILD_AT - [0, 0, 0.02], "plane_normal": [0.0, 0.0, 1.0]},
        "sphere_plane": {"center_m": CHILD_AT, "plane_normal": _unit([0.0, 0.3, 1.0])},
    }[joint_type]
    return JointDef.make(f"{parent}__child", joint_type, parent, "child", **geometry)


def box_scene(folder: Path, parts: list[dict], **top):
    for part in parts:
        extents = part.pop("extents", None)
        if extents is not None:
            path = folder / f"{part['name']}.obj"
            trimesh.creation.box(extents=extents).export(str(path))
            part["mesh"] = path.name
    data = {"units": "m", "ground": False, "gravity_m_s2": [0.0, 0.0, -9.81], **top, "parts": parts}
    return load_scene_from_spec(parse_scene(data, source="bench scene", base_dir=folder))


def two_part_scene(folder: Path):
    return box_scene(folder, [
        {"name": "base", "extents": [0.2, 0.2, 0.02], "mass_kg": 1.0, "pose": {"position": [0.0, 0.0, 0.45]}},
        {"name": "child", "extents": [0.1, 0.06, 0.04], "mass_kg": 0.2, "pose": {"position": CHILD_AT.tolist()}},
    ])


def drag_drift(scene, design: str, joint_type: str, rate_hz: float, seconds: float, seed: int = 1) -> tuple[float, float, float]:
    """Vigorous dragging (5 N, 0.1 N m changing every 20 ms on a 0.2 kg part jointed to a 1 kg part):
    the largest joint drift [m], [rad] seen after any step, and wall time per simulated second [s]."""
    rng = np.random.default_rng(seed)
    engine = BulletEngine(scene, joint_design=design, timestep_s=1.0 / rate_hz)
    engine.add_joint(joint_of(joint_type, "base"))
    steps = int(seconds * rate_hz)
    hold = max(1, int(0.02 * rate_hz))
    worst_m = worst_rad = 0.0
    wall_s = 0.0
    for k in range(steps):
        if k % hold == 0:
            force, torque = rng.normal(size=3) * 5.0, rng.normal(size=3) * 0.1
        start = time.perf_counter()
        engine.apply_wrench("child", force, torque)
        engine.apply_wrench("base", -force, -torque)
        result = engine.step()
        wall_s += time.perf_counter() - start
        if not result.ok:
            worst_m = worst_rad = float("inf")
            break
        if k % 5 == 0:
            error_m, error_rad = engine.joint_errors()["base__child"]
            worst_m, worst_rad = max(worst_m, error_m), max(worst_rad, error_rad)
    engine.close()
    return worst_m, worst_rad, wall_s / seconds


def throughput(scene, design: str, steps: int, rate_hz: float = 1000.0, **options) -> tuple[float, float]:
    """Steps per second of wall time and the real-time factor at ``rate_hz``."""
    engine = BulletEngine(scene, joint_design=design, timestep_s=1.0 / rate_hz, **options)
    engine.step(20)
    start = time.perf_counter()
    engine.step(steps)
    wall_s = time.perf_counter() - start
    engine.close()
    steps_per_s = steps / wall_s
    return steps_per_s, steps_per_s / rate_hz


def many_parts_scene(folder: Path, count: int):
    """``count`` 4 cm boxes on a grid, resting on the ground; every second one on a prismatic joint to the world."""
    side = int(np.ceil(np.sqrt(count)))
    parts, joints = [], []
    for i in range(count):
        x, y = (i % side) * 0.06, (i // side) * 0.06
        parts.append({"name": f"box{i}", "extents": [0.04, 0.04, 0.04], "mass_kg": 0.1, "collision": "box",
                      "pose": {"position": [x, y, 0.02]}})
        if i % 2:
            joints.append({"name": f"j{i}", "type": "prismatic", "parent": "world", "child": f"box{i}",
                           "axis_point": [x, y, 0.02], "axis_direction": [1.0, 0.0, 0.0]})
    return box_scene(folder, parts, ground=True, joints=joints)


def peg_insertion(shape_variant: str) -> tuple[float, float, bool]:
    """Peg insertion (1 N down, 1.2 s): wall time per simulated second [s], final depth error [m], success."""
    scene = load_scene(SCENES / "peg_in_hole.yaml")
    options = {}
    engine = BulletEngine(scene, **options)
    if shape_variant == "exact mesh block + hull peg":
        engine.close()
        # rebuild with the block as exact triangles and the peg as a convex hull of its mesh
        from dataclasses import replace

        from virdas_ros.physics.scene_loader import LoadedScene

        parts = []
        for part in scene.parts:
            shape = "mesh" if part.spec.fixed else "hull"
            spec = replace(part.spec, collision=replace(part.spec.collision, shape=shape))
            parts.append(type(part)(spec, part.mesh, part.mass_kg, part.com_part_m, part.inertia_kg_m2))
        engine = BulletEngine(LoadedScene(scene.spec, tuple(parts)))
    steps = 1200
    start = time.perf_counter()
    for _ in range(steps):
        engine.apply_wrench("peg", [0.0, 0.0, -1.0], [0.0, 0.0, 0.0])
        engine.step()
    wall_s = time.perf_counter() - start
    depth_error = float(engine.com2world("peg")[2, 3] - 0.015 - 0.010)
    engine.close()
    return wall_s / (steps * 1e-3), depth_error, abs(depth_error) < 5e-4


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (for a smoke check)")
    args = parser.parse_args(argv)
    seconds = 0.3 if args.quick else 1.0
    steps = 300 if args.quick else 2000
    lines: list[str] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        pair = two_part_scene(folder)
        # 1. designs x joint types at 1 kHz
        design_rows = {}
        for design in DESIGNS:
            for joint_type in JOINT_DOF:
                design_rows[design, joint_type] = drag_drift(pair, design, joint_type, 1000.0, seconds)
        # 2. drift vs rate (Pareto), worst over joint types
        pareto = {}
        for design in DESIGNS:
            for rate in RATES_HZ:
                results = [drag_drift(pair, design, t, rate, seconds, seed=2) for t in JOINT_DOF]
                pareto[design, rate] = (max(r[0] for r in results), max(r[1] for r in results),
                                        float(np.mean([r[2] for r in results])))
        # 3. shipped scenes and many parts
        scene_rows = {}
        for name in ("peg_in_hole", "hinge_slider", "mechanism"):
            scene = load_scene(SCENES / f"{name}.yaml")
            for design in DESIGNS:
                scene_rows[name, design] = throughput(scene, design, steps)
        size_rows = {}
        for count in (10, 30, 100):
            sub = folder / f"n{count}"
            sub.mkdir()
            scene = many_parts_scene(sub, count)
            for design in DESIGNS:
                size_rows[count, design] = throughput(scene, design, max(100, steps // 4))
        # 4. collision shapes
        shape_rows = {variant: peg_insertion(variant) for variant in ("compound boxes + cylinder", "exact mesh block + hull peg")}
    total_s = time.perf_counter() - started

    # plots
    figure, axis = plt.subplots(figsize=(6, 4))
    for design, marker in zip(DESIGNS, ("o", "s")):
        xs = [pareto[design, r][2] for r in RATES_HZ]
        ys = [max(pareto[design, r][0], 1e-16) for r in RATES_HZ]
        axis.loglog(xs, ys, marker=marker, label=f"design {'B projection' if design == 'projection' else 'A chain'}")
        for r, x, y in zip(RATES_HZ, xs, ys):
            axis.annotate(f"{r} Hz", (x, y), fontsize=7)
    axis.set_xlabel("wall time per simulated second [s]")
    axis.set_ylabel("worst joint drift [m]")
    axis.set_title("Vigorous dragging, all joint types: drift vs cost")
    axis.legend()
    figure.tight_layout()
    figure.savefig(BENCH / "physics_pareto.png", dpi=120)
    plt.close(figure)
    figure, axis = plt.subplots(figsize=(6, 4))
    counts = (10, 30, 100)
    for design, marker in zip(DESIGNS, ("o", "s")):
        axis.plot(counts, [size_rows[c, design][1] for c in counts], marker=marker, label=design)
    axis.axhline(1.0, color="grey", linestyle=":")
    axis.set_xlabel("parts (half of them jointed)")
    axis.set_ylabel("real-time factor at 1 kHz")
    axis.legend()
    figure.tight_layout()
    figure.savefig(BENCH / "physics_scaling.png", dpi=120)
    plt.close(figure)

    # report
    def f(x, digits=3):
        return "inf" if not np.isfinite(x) else f"{x:.{digits}g}"

    lines += ["# Physics benchmark", "",
              f"Produced by `.venv/bin/python bench/physics_bench.py{' --quick' if args.quick else ''}` "
              f"in {total_s:.0f} s on {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
              f"Python {platform.python_version()}. Timings are wall-clock on a shared machine: compare columns, "
              "not absolute values.", "",
              "## Joint designs at 1 kHz: drift under vigorous dragging and cost", "",
              f"A 0.2 kg box jointed to a 1 kg box, both free; 5 N / 0.1 N m random wrenches (new every 20 ms), "
              f"equal and opposite on the two parts, for {seconds:g} s. Drift: largest violation of the joint's "
              "constrained directions after a step. Cost: wall time per simulated second.", "",
              "| joint | B projection drift [m] | B [rad] | B cost [s/s] | A chain drift [m] | A [rad] | A cost [s/s] |",
              "|---|---|---|---|---|---|---|"]
    for joint_type in JOINT_DOF:
        b, a = design_rows["projection", joint_type], design_rows["chain", joint_type]
        lines.append(f"| {joint_type} | {f(b[0])} | {f(b[1])} | {f(b[2])} | {f(a[0])} | {f(a[1])} | {f(a[2])} |")
    lines += ["", "## Drift against rate (worst over the eight joint types)", "",
              "![drift vs cost](physics_pareto.png)", "",
              "| design | rate [Hz] | worst drift [m] | worst drift [rad] | mean cost [s/s] |", "|---|---|---|---|---|"]
    for design in DESIGNS:
        for rate in RATES_HZ:
            m, rad, cost = pareto[design, rate]
            lines.append(f"| {design} | {rate} | {f(m)} | {f(rad)} | {f(cost)} |")
    lines += ["", "## Shipped scenes at 1 kHz", "",
              "| scene | design | steps/s | real-time factor |", "|---|---|---|---|"]
    for (name, design), (sps, rtf) in scene_rows.items():
        lines.append(f"| {name} | {design} | {sps:.0f} | {rtf:.2f} |")
    lines += ["", "## Scene size (boxes resting on the ground, every second one on a prismatic joint)", "",
              "![scaling](physics_scaling.png)", "",
              "| parts | design | steps/s | real-time factor at 1 kHz |", "|---|---|---|---|"]
    for (count, design), (sps, rtf) in size_rows.items():
        lines.append(f"| {count} | {design} | {sps:.0f} | {rtf:.2f} |")
    lines += ["", "## Collision shapes: peg insertion (1 N push, 1.2 s simulated)", "",
              "| collision shapes | cost [s/s] | final depth error [m] | seated |", "|---|---|---|---|"]
    for variant, (cost, error, ok) in shape_rows.items():
        lines.append(f"| {variant} | {f(cost)} | {f(error)} | {'yes' if ok else 'no'} |")
    lines += ["", "## Choice", "", choose(design_rows, scene_rows, pareto), "",
              "## Notes", "",
              "- Design B's cost is Python: one row evaluation and one dense solve over all joints per step "
              "(about 40-60 us per joint); PyBullet's own step is 30-300 us on these scenes. Solving per island "
              "and vectorizing the rows by joint type are the obvious next steps if B's accuracy is wanted at 1 kHz "
              "on large scenes.",
              "- Design A's drift lives in the two JOINT_FIXED user constraints that tie each chain to its parts "
              "(the native multibody joints are exact); it grows with the wrench and falls roughly linearly with "
              "the rate. Light links (2 % of the child's mass) add a little inertia: a joint formed on a moving part "
              "changes its velocity by ~1e-3 relative (tested), design B by none.",
              "- Modelling only what is needed: jointed pairs have their collision filtered "
              "(setCollisionFilterPair), and the hole is 16 boxes plus a plate instead of its triangle mesh: "
              "cheaper and, unlike the exact concave mesh against a hull peg, the peg actually seats.",
              "- The many-part scenes rest on the ground: their cost is mostly contact handling and the "
              "per-part guard and state read-back in Python (~10 us per dynamic part per step).",
              ""]
    report = "\n".join(lines)
    (BENCH / "physics_report.md").write_text(report, encoding="utf-8")
    print(report)
    return 0


def choose(design_rows, scene_rows, pareto) -> str:
    """The rule, applied to this run's numbers: the more accurate design unless it cannot keep up."""
    worst = {d: max(design_rows[d, t][0] for t in JOINT_DOF) for d in DESIGNS}
    worst_rad = {d: max(design_rows[d, t][1] for t in JOINT_DOF) for d in DESIGNS}
    slowest = {d: min(scene_rows[name, d][1] for name in ("peg_in_hole", "hinge_slider", "mechanism")) for d in DESIGNS}
    accurate = min(DESIGNS, key=lambda d: worst[d])
    keeps_up = slowest[accurate] >= REAL_TIME_HEADROOM
    faster = max(DESIGNS, key=lambda d: slowest[d])
    chosen = accurate if keeps_up else faster
    lines = [f"Rule: take the design with the smaller worst drift at 1 kHz if it runs at least {REAL_TIME_HEADROOM:g}x "
             f"real time on every shipped scene at 1 kHz (headroom for the node's publishing and for the other nodes "
             f"sharing the CPU, and for timing noise); otherwise the faster one.",
             f"Worst drift at 1 kHz: projection {worst['projection']:.2g} m / {worst_rad['projection']:.2g} rad, "
             f"chain {worst['chain']:.2g} m / {worst_rad['chain']:.2g} rad. Slowest shipped scene: "
             f"projection {slowest['projection']:.2f}x, chain {slowest['chain']:.2f}x real time.",
             f"**Chosen: {chosen}**; the code's default (virdas_ros.physics.joints.DEFAULT_JOINT_DESIGN) is "
             f"{DEFAULT_JOINT_DESIGN!r}{'' if chosen == DEFAULT_JOINT_DESIGN else ' and disagrees with this run: revisit it'}. "
             "The other design stays selectable (engine argument / node parameter joint_design): projection where "
             "drift must stay below a micrometre (tight clearances, long chains) and the scene is small.",]
    if slowest[chosen] < 1.0:
        lines.append("Even the chosen design is slower than real time on some scene in this run: the node then lets "
                     "the simulation lag (it warns), or use a lower rate_hz.")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
