"""Per-step cost of the physics loop against Bullet's own step of the same world, in the same run.

For each scene (peg in hole, hinge and slider, the eleven-part mechanism, thirty boxes of which
fifteen are on prismatic joints), at 1 kHz with the default joint design:

- **bare**: ``pybullet.stepSimulation`` of the engine's own Bullet world;
- **engine step**: ``BulletEngine.step(1)`` (wrench applied, Bullet's step, state read, joint
  projection and write-back, divergence guard, last-good copy);
- **node tick**: the physics node's real-time path driven directly, without spinning: one
  ``advance`` of a publish period (10 steps, the held wrench applied each step) and
  ``publish_outputs`` (part states, contacts, markers at their rate), per step.

Each sample (10 steps: a publish period) of the engine or the tick follows a sample of 10 bare steps
from the same Bullet state (``saveState`` before, ``restoreState`` after the bare ones), so load on
the machine hits both alike; the table gives medians per step and their ratio. One part is held: a force that carries its
weight and swings it sideways, as a hand does.

- **PyBullet calls**: with the bare sample, the calls to PyBullet an engine step cannot do without, alone: the state
  read of every moving part, the write-back of every jointed one (of the values just read) and the held part's
  ``applyExternalForce`` (a zero force), each round timed after a Bullet step of its own (untimed: the calls meet
  the caches as an engine step leaves them). The reads and writes are the engine's own: its compiled calls of
  PyBullet's C API (``virdas_ros.physics.bullet_direct``, one state request and one pose command a body) where it
  uses them, PyBullet's per-body functions (two of each a body) where not; the table says which. ``calls floor over
  bare`` (bare + calls over bare) is the ratio an engine step with no work of its own would reach.

Run: ``.venv/bin/python bench/loop_cost.py [--quick]`` (prints the table, writes bench/loop_cost.md and
bench/loop_cost.json); ``make bench`` runs it as the ``loop_cost`` case of bench/run_all.py.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import pybullet  # noqa: E402
import trimesh  # noqa: E402
import yaml  # noqa: E402

from virdas_ros.physics import bullet_direct  # noqa: E402
from virdas_ros.physics.engine import BulletEngine  # noqa: E402
from virdas_ros.physics.scene_loader import load_scene  # noqa: E402

BENCH = REPO / "bench"
SCENES = REPO / "scenes"
RATE_HZ = 1000.0
STEPS_PER_TICK = 10  # 1 kHz physics, 100 Hz outputs: the node's defaults
# The targets for the engine step against Bullet's own step; the other scenes have none.
TARGETS = {"peg_in_hole": 3.0, "mechanism": 1.5}
HELD = {"peg_in_hole": "peg", "hinge_slider": "slider", "mechanism": "slider", "boxes30": "box0"}


def boxes_scene(folder: Path, count: int = 30) -> Path:
    """``count`` 4 cm boxes on a grid on the ground, every second one on a prismatic joint to the
    world (as bench/physics_bench.py's many-part scene), written as a scene file."""
    side = int(math.ceil(math.sqrt(count)))
    trimesh.creation.box(extents=[0.04, 0.04, 0.04]).export(str(folder / "box.obj"))
    parts, joints = [], []
    for i in range(count):
        x, y = (i % side) * 0.06, (i // side) * 0.06
        parts.append({"name": f"box{i}", "mesh": "box.obj", "mass_kg": 0.1, "collision": "box",
                      "pose": {"position": [x, y, 0.02]}})
        if i % 2:
            joints.append({"name": f"j{i}", "type": "prismatic", "parent": "world", "child": f"box{i}",
                           "axis_point": [x, y, 0.02], "axis_direction": [1.0, 0.0, 0.0]})
    path = folder / "boxes30.yaml"
    path.write_text(yaml.safe_dump({"name": "boxes30", "units": "m", "ground": True, "gravity_m_s2": [0.0, 0.0, -9.81],
                                    "parts": parts, "joints": joints}), encoding="utf-8")
    return path


def scene_paths(folder: Path) -> dict[str, Path]:
    return {"peg_in_hole": SCENES / "peg_in_hole.yaml", "hinge_slider": SCENES / "hinge_slider.yaml",
            "mechanism": SCENES / "mechanism.yaml", "boxes30": boxes_scene(folder)}


def held_force_n(engine: BulletEngine, part: str, time_s: float) -> np.ndarray:
    """A hand's force on ``part`` (scene frame): its weight carried, and a 1 Hz sideways swing of 0.2 g."""
    mass_kg = pybullet.getDynamicsInfo(engine.bodies[engine.index_of(part)].body_id, -1, physicsClientId=engine.client)[0]
    return mass_kg * 9.81 * np.array([0.2 * math.sin(2 * math.pi * time_s), 0.0, 1.0])


def bare_step_s(engine: BulletEngine, steps: int = 1) -> float:
    """Wall time of ``steps`` bare Bullet steps of the engine's world, which is then put back as it was."""
    client = engine.client
    saved = pybullet.saveState(physicsClientId=client)
    start = time.perf_counter()
    for _ in range(steps):
        pybullet.stepSimulation(physicsClientId=client)
    elapsed = time.perf_counter() - start
    pybullet.restoreState(saved, physicsClientId=client)
    pybullet.removeState(saved, physicsClientId=client)
    return elapsed


def calls_s(engine: BulletEngine, part: str, steps: int = 1) -> float:
    """Wall time of ``steps`` rounds of the PyBullet calls of an engine step (see the module's docstring),
    each after an untimed Bullet step, on the engine's world, which is then put back as it was."""
    client = engine.client
    moving = [engine.bodies[i].body_id for i in engine._dynamic]
    jointed = [engine.bodies[i].body_id for i in sorted({i for r in engine._joints.values()
                                                          for i in (r.parent_index, r.child_index)
                                                          if i is not None and not engine.bodies[i].fixed})]
    held = engine.bodies[engine.index_of(part)].body_id
    handle = engine._direct_handle
    moving_ids, jointed_ids = np.array(moving, dtype=np.int32), np.array(jointed, dtype=np.int32)
    position_of = {body_id: k for k, body_id in enumerate(moving)}
    jointed_rows = np.array([position_of[body_id] for body_id in jointed], dtype=np.int64)
    rows = np.zeros((len(moving), 13))
    saved = pybullet.saveState(physicsClientId=client)
    elapsed = 0.0
    for _ in range(steps):
        pybullet.stepSimulation(client)
        start = time.perf_counter()
        pybullet.applyExternalForce(held, -1, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], pybullet.WORLD_FRAME, client)
        if handle is not None:
            bullet_direct.read_rows(handle, moving_ids, rows)
            bullet_direct.write_rows(handle, jointed_ids, rows[jointed_rows])
        else:
            states = {}
            for body_id in moving:
                states[body_id] = (pybullet.getBasePositionAndOrientation(body_id, client),
                                   pybullet.getBaseVelocity(body_id, client))
            for body_id in jointed:
                (position, quaternion), (linear, angular) = states[body_id]
                pybullet.resetBasePositionAndOrientation(body_id, position, quaternion, client)
                pybullet.resetBaseVelocity(body_id, linear, angular, client)
        elapsed += time.perf_counter() - start
    pybullet.restoreState(saved, physicsClientId=client)
    pybullet.removeState(saved, physicsClientId=client)
    return elapsed


def engine_samples(scene_path: Path, part: str, blocks: int) -> tuple[list[float], list[float], list[float], str]:
    """Per-step wall times [s] of the bare step, of ``BulletEngine.step(1)`` and of the PyBullet calls alone
    (``calls_s``), paired, each the mean of a block of STEPS_PER_TICK steps (the first step after
    ``restoreState`` costs Bullet more than the others)."""
    engine = BulletEngine(load_scene(scene_path), timestep_s=1.0 / RATE_HZ)
    state_calls = "pybullet functions" if engine._direct_handle is None else "compiled C API"
    bare, stepped, calls = [], [], []
    force_n = held_force_n(engine, part, 0.0)
    try:
        for k in range(blocks + 5):
            bare_s = bare_step_s(engine, STEPS_PER_TICK)
            calls_block_s = calls_s(engine, part, STEPS_PER_TICK)
            step_s = 0.0
            for _ in range(STEPS_PER_TICK):
                engine.apply_wrench(part, force_n, np.zeros(3))
                start = time.perf_counter()
                engine.step(1)
                step_s += time.perf_counter() - start
            force_n = held_force_n(engine, part, engine.time)
            if k >= 5:  # the first steps settle the contacts
                bare.append(bare_s / STEPS_PER_TICK)
                stepped.append(step_s / STEPS_PER_TICK)
                calls.append(calls_block_s / STEPS_PER_TICK)
    finally:
        engine.close()
    return bare, stepped, calls, state_calls


def tick_samples(scene_path: Path, part: str, ticks: int) -> tuple[list[float], list[float]]:
    """Per-step wall times [s] of the bare step and of the physics node's advance + publish_outputs, paired per tick."""
    from scipy.spatial.transform import Rotation

    from virdas_ros.nodes.physics import PhysicsNode
    from virdas_ros.testing.ros_harness import ros_graph
    from rclpy.parameter import Parameter

    bare, ticked = [], []
    with ros_graph() as graph:
        node = PhysicsNode(context=graph.context, parameter_overrides=[Parameter("scene", value=str(scene_path))])
        graph.nodes.append(node)  # destroyed with the graph; never spun
        engine = node.engine
        for k in range(ticks + 5):
            bare_s = bare_step_s(engine, STEPS_PER_TICK)
            # the hand wrench as the stiffness controller sends it: in the part's COM axes, fresh
            com2world = engine.com2world(part)
            force_com = Rotation.from_matrix(com2world[:3, :3]).inv().apply(held_force_n(engine, part, engine.time))
            node.wrenches[part] = (force_com, np.zeros(3), engine.time)
            start = time.perf_counter()
            node.advance(STEPS_PER_TICK)
            node.publish_outputs()
            tick_s = time.perf_counter() - start
            if k >= 5:
                bare.append(bare_s / STEPS_PER_TICK)
                ticked.append(tick_s / STEPS_PER_TICK)
    return bare, ticked


def measure(quick: bool = False) -> dict:
    """Every scene's medians [us per step] and ratios; the case dict bench/run_all.py reports."""
    samples, ticks = (40, 40) if quick else (400, 300)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, path in scene_paths(Path(tmp)).items():
            part = HELD[name]
            bare, stepped, calls, state_calls = engine_samples(path, part, samples)
            tick_bare, ticked = tick_samples(path, part, ticks)
            engine_ratio = statistics.median(stepped) / statistics.median(bare)
            tick_ratio = statistics.median(ticked) / statistics.median(tick_bare)
            target = TARGETS.get(name)
            rows.append({
                "scene": name, "parts": len(load_scene(path).parts),
                "bare_step_us": 1e6 * statistics.median(bare), "engine_step_us": 1e6 * statistics.median(stepped),
                "engine_over_bare": engine_ratio, "target": target,
                "engine_within_target": None if target is None else engine_ratio <= target,
                "state_calls": state_calls, "pybullet_calls_us": 1e6 * statistics.median(calls),
                "calls_floor_over_bare": (statistics.median(bare) + statistics.median(calls)) / statistics.median(bare),
                "tick_bare_step_us": 1e6 * statistics.median(tick_bare), "node_tick_us_per_step": 1e6 * statistics.median(ticked),
                "tick_over_bare": tick_ratio,
                # the share of each simulated millisecond the node's tick needs: above 1 it cannot keep real time
                "tick_real_time_load": statistics.median(ticked) * RATE_HZ,
            })
    return {"title": "Loop cost: the engine step and the physics node's tick against Bullet's own step (1 kHz, median per step)",
            "rows": rows, "samples": samples, "ticks": ticks, "load_average_1min": os.getloadavg()[0]}


COLUMNS = ["scene", "parts", "bare_step_us", "engine_step_us", "engine_over_bare", "target", "engine_within_target",
           "state_calls", "pybullet_calls_us", "calls_floor_over_bare",
           "tick_bare_step_us", "node_tick_us_per_step", "tick_over_bare", "tick_real_time_load"]


def cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "pass" if value else "FAIL"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def markdown(case: dict, command: str) -> str:
    lines = [f"# {case['title']}", "",
             f"Produced by `{command}` ({case['samples']} blocks of 10 engine steps and {case['ticks']} "
             f"ticks of 10 steps per scene; load average {case['load_average_1min']:.2f} on {os.cpu_count()} CPUs at "
             "the end). Targets: the engine step at most 3x Bullet's own step on the peg scene, 1.5x on the mechanism. "
             "`pybullet calls us`: the PyBullet calls of an engine step alone (state reads of the moving parts, "
             "write-backs of the jointed ones, the held part's force), made as `state calls` says: the engine's "
             "compiled calls of PyBullet's C API, or PyBullet's per-body functions; `calls floor over bare`: bare plus "
             "those calls over bare, what an engine step with no work of its own would reach. "
             "`tick real time load`: node tick per step over the 1 ms it simulates (above 1, the node cannot keep real "
             "time).", "",
             "| " + " | ".join(c.replace("_", " ") for c in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in case["rows"]:
        lines.append("| " + " | ".join(cell(row[c]) for c in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer samples (a smoke check; the report says how many)")
    args = parser.parse_args(argv)
    case = measure(args.quick)
    text = markdown(case, ".venv/bin/python bench/loop_cost.py" + (" --quick" if args.quick else ""))
    (BENCH / "loop_cost.md").write_text(text, encoding="utf-8")
    (BENCH / "loop_cost.json").write_text(json.dumps(case, indent=1), encoding="utf-8")
    print(text)
    return 0 if all(row["engine_within_target"] in (None, True) for row in case["rows"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
