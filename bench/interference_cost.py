"""Per-step cost of geometric mode's interference check against geometric mode without it, in the same run.

Two engines on the same scene in geometric mode, one with ``interference`` (Bullet's closest-point
queries, a bisection of a blocked step, the rest slid along the contacts) and one without, are given
the same commanded displacements. Each sample is 100 steps of one engine then 100 of the other (the
order alternating), so load on the machine hits both alike; the table gives the median cost per step
of each and the difference, the cost of the check.

Cases:
- **peg carried**: the peg of scenes/peg_in_hole.yaml carried in a circle 20 mm above the block (near
  it, so the block is queried at every step; nothing is hit: one query a step);
- **peg pushed on the bottom**: the peg on its cylindrical joint pushed down on the hole's bottom at
  every step (blocked at every step: the end and start queries, the bisection, the slide);
- **mechanism slider**: the slider of scenes/mechanism.yaml moved to and fro along its prismatic joint
  among the mechanism's parts (its hull rests within Bullet's 1 mm hull margin of the rail's, so the
  start of each step is queried too).

Run: ``.venv/bin/python bench/interference_cost.py [--quick]`` (prints the table, writes
bench/interference_cost.md and bench/interference_cost.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from virdas_ros.core.joint_motion import JointDef  # noqa: E402
from virdas_ros.physics.engine import BulletEngine  # noqa: E402
from virdas_ros.physics.scene_loader import load_scene  # noqa: E402

BENCH = REPO / "bench"
SCENES = REPO / "scenes"
STEPS_PER_SAMPLE = 100


def place(engine: BulletEngine, part: str, position_m) -> None:
    state = engine.get_state()
    positions_m = state.positions_m.copy()
    positions_m[state.names.index(part)] = position_m
    engine.set_state(dataclasses.replace(state, positions_m=positions_m))


def peg_carried(interference: bool):
    engine = BulletEngine(load_scene(SCENES / "peg_in_hole.yaml"), mode="geometric", interference=interference)
    place(engine, "peg", [0.02, 0.0, 0.055])  # bottom 20 mm above the block's top

    def command(k: int) -> None:
        angle = 2.0 * np.pi * k / 2000.0  # a 20 mm circle every 2 s
        step = 2.0 * np.pi / 2000.0 * 0.02
        engine.command_displacement("peg", [-step * np.sin(angle), step * np.cos(angle), 0.0], [0.0, 0.0, 0.0])
    return engine, command


def peg_pushed(interference: bool):
    engine = BulletEngine(load_scene(SCENES / "peg_in_hole.yaml"), mode="geometric", interference=interference)
    place(engine, "peg", [0.0, 0.0, 0.0251])  # 0.1 mm above the bottom
    engine.add_joint(JointDef.make("block__peg", "cylindrical", "block", "peg", axis_point_m=[0, 0, 0.02],
                                   axis_direction=[0, 0, 1]))

    def command(k: int) -> None:
        # down 0.1 mm a step: with the check every step is stopped on the bottom; without it the peg
        # goes on down through the block (the same joint work a step)
        engine.command_displacement("peg", [0.0, 0.0, -0.1e-3], [0.0, 0.0, 0.0])
    return engine, command


def mechanism_slider(interference: bool):
    engine = BulletEngine(load_scene(SCENES / "mechanism.yaml"), mode="geometric", interference=interference)

    def command(k: int) -> None:
        engine.command_displacement("slider", [2e-5 * np.sign(np.sin(2.0 * np.pi * k / 1000.0)), 0.0, 0.0], [0.0, 0.0, 0.0])
    return engine, command


CASES = {"peg carried": peg_carried, "peg pushed on the bottom": peg_pushed, "mechanism slider": mechanism_slider}


def sample(engine: BulletEngine, command, start: int) -> float:
    """Seconds per step over STEPS_PER_SAMPLE commanded steps."""
    begin = time.perf_counter()
    for k in range(start, start + STEPS_PER_SAMPLE):
        command(k)
        engine.step(1)
    return (time.perf_counter() - begin) / STEPS_PER_SAMPLE


def measure(quick: bool) -> dict:
    samples = 10 if quick else 40
    rows = {}
    for name, build in CASES.items():
        with_check, with_command = build(True)
        without_check, without_command = build(False)
        on, off, blocked_steps = [], [], 0
        for n in range(samples):
            start = n * STEPS_PER_SAMPLE
            if n % 2 == 0:
                on.append(sample(with_check, with_command, start))
                off.append(sample(without_check, without_command, start))
            else:
                off.append(sample(without_check, without_command, start))
                on.append(sample(with_check, with_command, start))
            blocked_steps += bool(with_check.blocked())
        on_us, off_us = 1e6 * statistics.median(on), 1e6 * statistics.median(off)
        rows[name] = {"with_us": on_us, "without_us": off_us, "check_us": on_us - off_us, "ratio": on_us / off_us,
                      "samples": samples, "samples_ending_blocked": blocked_steps}
        with_check.close()
        without_check.close()
        print(f"{name:26s} with {on_us:8.1f} us/step  without {off_us:8.1f}  check {on_us - off_us:8.1f}  "
              f"x{on_us / off_us:5.2f}", flush=True)
    return {"steps_per_sample": STEPS_PER_SAMPLE, "load_average": os.getloadavg()[0], "cases": rows}


def write_report(result: dict) -> None:
    lines = ["# Cost of the interference check in geometric mode", "",
             "`.venv/bin/python bench/interference_cost.py` (bench/interference_cost.py says how): the engine step in "
             "geometric mode with and without the interference check, same commands, same run, medians of "
             f"{next(iter(result['cases'].values()))['samples']} samples of {result['steps_per_sample']} steps, "
             f"load average {result['load_average']:.1f} at the end.", "",
             "| case | with the check [us/step] | without [us/step] | the check [us/step] | ratio | samples ending blocked |",
             "|---|---|---|---|---|---|"]
    for name, row in result["cases"].items():
        lines.append(f"| {name} | {row['with_us']:.1f} | {row['without_us']:.1f} | {row['check_us']:.1f} | {row['ratio']:.2f} "
                     f"| {row['samples_ending_blocked']} of {row['samples']} |")
    (BENCH / "interference_cost.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (BENCH / "interference_cost.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 samples per case instead of 40")
    parser.add_argument("--no-write", action="store_true", help="print only; leave the committed report alone")
    args = parser.parse_args(argv)
    result = measure(args.quick)
    if not args.no_write:
        write_report(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
