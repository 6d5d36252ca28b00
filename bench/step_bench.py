"""The scene imported from STEP against the hand-made one: import time, mass properties, physics cost, insertion.

Both scenes hold the same geometry (scenes/peg_in_hole.yaml by hand, scenes/peg_in_block.yaml by
`virdas scene from-step`). The peg starts 0.5 mm above the hole's mouth on its axis and is pushed
down (1 N) and sideways against the wall (0.3 N, with a small tilting torque) through contacts
alone, no joint, at 1 kHz: cost [s per simulated second], depth error at the end, seated or not.
Run by bench/run_all.py (case ``step_scene``) or alone:
    .venv/bin/python bench/step_bench.py [--quick]    # writes bench/step_report.md
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from virdas_ros.physics.engine import BulletEngine  # noqa: E402
from virdas_ros.physics.scene_loader import LoadedPart, LoadedScene, load_scene  # noqa: E402

SCENES = REPO / "scenes"
BENCH = REPO / "bench"
SEATED_Z_M = 0.010 + 0.015  # the peg's centre with its end on the hole's bottom
PUSHES = {"straight down (1 N)": ([0.0, 0.0, -1.0], [0.0, 0.0, 0.0]),
          "down and against the wall (1 N, 0.3 N, 2 mN m)": ([0.3, 0.0, -1.0], [0.0, 0.002, 0.0])}


def peg_over_hole(scene: LoadedScene) -> LoadedScene:
    parts = []
    for part in scene.parts:
        if part.name == "peg":
            pose = part.spec.part2world.copy()
            pose[:3, 3] = [0.0, 0.0, 0.020 + 0.015 + 0.0005]
            part = LoadedPart(replace(part.spec, part2world=pose), part.mesh, part.mass_kg, part.com_part_m, part.inertia_kg_m2)
        parts.append(part)
    return LoadedScene(scene.spec, tuple(parts))


def insertion(scene: LoadedScene, force_n, torque_nm, seconds: float) -> dict:
    engine = BulletEngine(peg_over_hole(scene))
    steps = int(round(seconds * 1000))
    wall = 0.0
    for _ in range(steps):
        engine.apply_wrench("peg", force_n, torque_nm)
        start = time.perf_counter()
        engine.step()
        wall += time.perf_counter() - start
    peg2world = engine.com2world("peg")
    engine.close()
    depth_error = float(peg2world[2, 3] - SEATED_Z_M)
    return {"cost_s_per_s": wall / seconds, "depth_error_m": depth_error, "seated": bool(abs(depth_error) < 5e-4),
            "lateral_m": float(np.linalg.norm(peg2world[:2, 3])),
            "tilt_deg": float(np.degrees(np.arccos(np.clip(peg2world[2, 2], -1.0, 1.0))))}


def case_step_scene(folder: Path, quick: bool) -> dict:
    """Rows for bench/run_all.py: each scene under each push, plus the import itself."""
    from virdas_ros.cad.importer import ImportSettings, import_step

    seconds = 0.6 if quick else 1.5
    started = time.perf_counter()
    imported = import_step(SCENES / "cad" / "peg_in_block.step", folder / "peg_in_block.yaml", ImportSettings(fixed=("block",)))
    import_s = time.perf_counter() - started
    rows = [{"variant": "import of scenes/cad/peg_in_block.step (read, analyse, cut, write)", "wall_s": import_s,
             "parts": len(imported.parts), "relations": len(imported.scene["constraints"])}]
    scenes = {"hand-made peg_in_hole.yaml (16-box ring + plate)": load_scene(SCENES / "peg_in_hole.yaml"),
              "from STEP peg_in_block.yaml (B-rep convex pieces)": load_scene(SCENES / "peg_in_block.yaml")}
    for label, scene in scenes.items():
        peg, block = scene.part("peg"), scene.part("block")
        collision = block.spec.collision
        rows.append({"variant": f"{label}: masses", "peg_mass_kg": peg.mass_kg, "peg_izz_kg_m2": float(peg.inertia_kg_m2[2, 2]),
                     "block_collision_pieces": len(collision.boxes) + len(collision.mesh_paths)})
        for push, (force, torque) in PUSHES.items():
            rows.append({"variant": f"{label}: {push}", **insertion(scene, force, torque, seconds)})
    exact_mass = 7850.0 * np.pi * 0.005 ** 2 * 0.030
    rows.append({"variant": "closed form: steel peg 10 mm x 30 mm", "peg_mass_kg": exact_mass,
                 "peg_izz_kg_m2": exact_mass * 0.005 ** 2 / 2})
    return {"title": f"Peg-in-hole scene from STEP against the hand-made one (contacts only, 1 kHz, {seconds:g} s)",
            "rows": rows}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        case = case_step_scene(Path(tmp), args.quick)
    keys = sorted({k for row in case["rows"] for k in row}, key=lambda k: (k != "variant", k))
    lines = [f"# {case['title']}", "", __doc__.split("\n\n")[0].strip(), "",
             "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for row in case["rows"]:
        cells = []
        for key in keys:
            value = row.get(key, "")
            cells.append(f"{value:.4g}" if isinstance(value, float) else str(value))
        lines.append("| " + " | ".join(cells) + " |")
    (BENCH / "step_report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (BENCH / "step_results.json").write_text(json.dumps(case, indent=1, default=float), encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
