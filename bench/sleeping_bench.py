"""Idle parts asleep and pairs that can never touch left unchecked: their saving on 30- and 100-part scenes.

A case of `make bench` (bench/run_all.py, "sleeping"); also runs on its own:
    .venv/bin/python bench/sleeping_bench.py [--quick]
The generated scenes are those of bench/physics_bench.py's many_parts_scene (4 cm boxes on a
grid, resting on the ground, every second one on a prismatic joint to the world along x), on a
6 cm grid (dense: the broadphase boxes of neighbours overlap, so sliders of different rows are
checked against each other although they can never touch, and Bullet links all parts into one
island) and on a 10 cm grid (sparse: every part is an island of its own). Each scene runs idle,
and with one free box pushed back and forth by a hand-like force. Every variant runs in the same
process, one after the other, REPEATS times interleaved (a change of load on the shared machine
falls on every variant alike); the median is reported. Cost = CPU time of this process per
simulated second (on the shared machine the wall time mostly measures the other loads; it is
reported beside it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

import physics_bench  # noqa: E402
from virdas_ros.core.scene import SleepSpec  # noqa: E402
from virdas_ros.physics.engine import BulletEngine  # noqa: E402

SIZES = (30, 100)
VARIANTS = (("neither", False, False), ("sleeping", True, False), ("pair filtering", False, True),
            ("sleeping + pair filtering", True, True))
PUSHED = "box0"  # a free box at a grid corner


def measure_one(scene, sleeping: bool, filtering: bool, pushed: bool, settle_s: float, seconds: float) -> dict:
    engine = BulletEngine(scene, sleeping=SleepSpec(enabled=sleeping), pair_filtering=filtering)
    steps = int(round(seconds / engine.timestep))

    def push(k: int) -> None:
        if pushed:  # 0.3 N along x, reversed every 0.5 s: the box slides back and forth in its row
            engine.apply_wrench(PUSHED, [0.3 if (k // 500) % 2 == 0 else -0.3, 0.0, 0.0], np.zeros(3))

    for _k in range(int(round(settle_s / engine.timestep))):
        engine.step()
    start = engine.part2world(PUSHED)[:3, 3].copy()
    travel, wall, cpu = 0.0, 0.0, 0.0
    for k in range(steps):
        push(k)
        began, began_cpu = time.perf_counter(), time.process_time()
        engine.step()
        cpu += time.process_time() - began_cpu
        wall += time.perf_counter() - began
        if k % 50 == 0:
            travel = max(travel, float(np.linalg.norm(engine.part2world(PUSHED)[:3, 3] - start)))
    row = {"cost_s_per_s": cpu / seconds, "wall_s_per_s": wall / seconds, "asleep_at_end": len(engine.asleep_parts),
           "filtered_pairs": len(engine.filtered_pairs), "pushed_travel_m": travel}
    engine.close()
    return row


def grid_scene(folder: Path, count: int, spacing_m: float):
    """many_parts_scene's boxes and sliders on a grid of ``spacing_m``."""
    side = int(np.ceil(np.sqrt(count)))
    parts, joints = [], []
    for i in range(count):
        x, y = (i % side) * spacing_m, (i // side) * spacing_m
        parts.append({"name": f"box{i}", "extents": [0.04, 0.04, 0.04], "mass_kg": 0.1, "collision": "box",
                      "pose": {"position": [x, y, 0.02]}})
        if i % 2:
            joints.append({"name": f"j{i}", "type": "prismatic", "parent": "world", "child": f"box{i}",
                           "axis_point": [x, y, 0.02], "axis_direction": [1.0, 0.0, 0.0]})
    return physics_bench.box_scene(folder, parts, ground=True, joints=joints)


LAYOUTS = (("6 cm grid", 0.06), ("10 cm grid", 0.10))
REPEATS = 3  # one run each is at the mercy of the machine's other loads


def measure(quick: bool, folder: Path) -> dict:
    settle_s, seconds = (0.6, 0.3) if quick else (0.7, 0.5)
    repeats = 1 if quick else REPEATS
    rows = []
    for count in SIZES:
        for layout, spacing in LAYOUTS:
            sub = folder / f"parts{count}_{spacing:g}"
            sub.mkdir(exist_ok=True)
            scene = grid_scene(sub, count, spacing)
            for load in ("idle", "one part pushed"):
                runs = {label: [] for label, _, _ in VARIANTS}
                for _ in range(repeats):  # interleaved: a load change on the shared machine hits every variant
                    for label, sleeping, filtering in VARIANTS:
                        runs[label].append(measure_one(scene, sleeping, filtering, load != "idle", settle_s, seconds))
                        print(f"sleeping bench: {count} parts, {layout}, {load}, {label}: "
                              f"{runs[label][-1]['cost_s_per_s']:.3f} s/s", file=sys.stderr, flush=True)
                baseline = float(np.median([r["cost_s_per_s"] for r in runs["neither"]]))
                for label, _, _ in VARIANTS:
                    cost = float(np.median([r["cost_s_per_s"] for r in runs[label]]))
                    wall = float(np.median([r["wall_s_per_s"] for r in runs[label]]))
                    row = {**runs[label][-1], "cost_s_per_s": cost, "wall_s_per_s": wall}
                    rows.append({"variant": f"{count} parts, {layout}, {load}: {label}", **row,
                                 "saving_percent": 100.0 * (1.0 - cost / baseline)})
    return {"title": "Idle parts asleep and pair filtering (generated 30- and 100-part scenes)", "rows": rows,
            "columns": ["variant", "cost_s_per_s", "saving_percent", "wall_s_per_s", "asleep_at_end", "filtered_pairs",
                        "pushed_travel_m"],
            "note": (f"Each row: the median of {repeats} run(s) of {seconds:g} s simulated at 1 kHz after {settle_s:g} s of "
                     "settling, projection joints; cost: CPU seconds of the bench process per simulated second; saving: "
                     "against the row 'neither' of the same scene and load, measured in the same run (negative: dearer); "
                     "wall: wall seconds per simulated second, the same runs' median. Sleeping: "
                     "scene `sleeping:` (0.5 s still below 5 mm/s and 0.05 rad/s; virdas_ros/physics/engine.py); "
                     "pair filtering: pairs whose reaches never meet are not collision-checked "
                     "(virdas_ros/core/reach.py). 'pushed travel m': how far the pushed box went (the same with and "
                     "without: the savings do not change what moves).")}


def case_sleeping(folder: Path, quick: bool) -> dict:
    """The case for bench/run_all.py."""
    return measure(quick, folder)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (a smoke check)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        case = measure(args.quick, Path(tmp))
    for row in case["rows"]:
        print(f"{row['variant']:66s} {row['cost_s_per_s']:7.3f} s/s  saving {row['saving_percent']:5.1f} %  "
              f"asleep {row['asleep_at_end']:3d}  filtered {row['filtered_pairs']:4d}  travel {row['pushed_travel_m']:.4f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
