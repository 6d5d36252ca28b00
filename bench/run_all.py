"""The benchmark suite (`make bench`): error against cost for every hard case, engine and setting.

Writes bench/report.md, bench/results.json (every figure) and bench/bench_*.png. Cost is wall time
per simulated second [s/s] (below 1: faster than real time); errors are against analytic
references where they exist. A benchmark, not a test: timings depend on the machine and its load.

Run:  .venv/bin/python bench/run_all.py [--quick] [--only CASE ...]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pybullet  # noqa: E402
from scipy.interpolate import CubicHermiteSpline  # noqa: E402
from scipy.special import ellipk  # noqa: E402
from tqdm import tqdm  # noqa: E402

import physics_bench  # noqa: E402
import sleeping_bench  # noqa: E402
import step_bench  # noqa: E402
from virdas_ros.core.reference_integrator import ReferenceIntegrator, RigidBody, RigidState  # noqa: E402
from virdas_ros.core.stiffness import STIFFNESS_SAFETY_FACTOR, stiffness_limit  # noqa: E402
from virdas_ros.physics.engine import BulletEngine  # noqa: E402
from virdas_ros.physics.factory import make_engine  # noqa: E402
from virdas_ros.physics.joints import DEFAULT_JOINT_DESIGN  # noqa: E402
from virdas_ros.physics.scene_loader import LoadedPart, LoadedScene, load_scene  # noqa: E402

BENCH = REPO / "bench"
SCENES = REPO / "scenes"
G = 9.81
STEPS_S = (1.0 / 240.0, 2e-3, 1e-3, 5e-4)  # 1/240 s is PyBullet's own default step
ITERATIONS = (10, 50, 200)  # PyBullet's default and the project's: 50
ENGINES = {
    "bullet chain": {"engine": "bullet", "joint_design": "chain"},
    "bullet projection": {"engine": "bullet", "joint_design": "projection"},
    # the same design without its numba kernel: the numpy batched path, the baseline of the kernel's speed-up
    "bullet projection (numpy)": {"engine": "bullet", "joint_design": "projection", "compiled_projection": False},
    "reference RK4": {"engine": "reference"},
}
DRIFT_TARGET_M, DRIFT_TARGET_RAD = 1e-4, math.radians(0.1)
PERIOD_TARGET = 1e-6
DRAG_DAMPING_1_S = 10.0
HIGHER_IS_BETTER = {"ratio_to_clamp"}


def new_engine(scene, label: str, timestep_s: float, iterations: int = 50, **extra):
    options = dict(ENGINES[label], timestep_s=timestep_s, **extra)
    if options["engine"] == "bullet":
        options["solver_iterations"] = iterations
    return make_engine(scene, **options)


def timed_run(engine, steps: int, before_step=None, after_step=None) -> tuple[float, int]:
    """Step ``steps`` times; only the step is timed (the wrenches come from another node in the graph).
    Returns (wall [s], rollbacks)."""
    wall, rollbacks = 0.0, 0
    for k in range(steps):
        if before_step is not None:
            before_step(k)
        start = time.perf_counter()
        result = engine.step()
        wall += time.perf_counter() - start
        rollbacks += int(result.rolled_back)
        if after_step is not None:
            after_step(k)
    return wall, rollbacks


def point(label: str, timestep_s: float, iterations: int | None, cost: float, **metrics) -> dict:
    return {"engine": label, "timestep_s": timestep_s, "rate_hz": round(1.0 / timestep_s, 3), "iterations": iterations,
            "cost_s_per_s": cost, **{k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in metrics.items()}}


def sweeps(labels, with_iterations: bool = True):
    """(label, step, iterations): every step at the default iterations, and the iterations at 1 ms (Bullet)."""
    for label in labels:
        for h in STEPS_S:
            yield label, h, (50 if label.startswith("bullet") else None)
        if with_iterations and label.startswith("bullet"):
            for iterations in ITERATIONS:
                if iterations != 50:
                    yield label, 1e-3, iterations


def energy(engine, scene) -> float:
    total = 0.0
    gravity = scene.spec.gravity_m_s2
    for state in engine.part_states():
        if state.fixed:
            continue
        part = scene.part(state.name)
        rotation = engine.com2world(state.name)[:3, :3]
        inertia = rotation @ part.inertia_kg_m2 @ rotation.T
        total += (0.5 * part.mass_kg * state.linear_m_s @ state.linear_m_s
                  + 0.5 * state.angular_rad_s @ inertia @ state.angular_rad_s)
        total -= part.mass_kg * gravity @ state.position_m
    return total


def first_crossings(times, values, rates) -> tuple[float | None, float | None]:
    """First downward and the following upward zero crossing (cubic Hermite)."""
    found = {}
    for k in range(len(times) - 1):
        a, b = values[k], values[k + 1]
        direction = "down" if a > 0 >= b else "up" if a < 0 <= b else None
        if direction is None or direction in found or (direction == "up" and "down" not in found):
            continue
        spline = CubicHermiteSpline(times[k:k + 2], values[k:k + 2], rates[k:k + 2])
        roots = [r for r in spline.roots() if times[k] - 1e-12 <= r <= times[k + 1] + 1e-12]
        found[direction] = roots[0] if roots else times[k]
    return found.get("down"), found.get("up")


# --- cases --------------------------------------------------------------------------------
def case_pendulum(folder: Path, quick: bool) -> dict:
    theta0, length = 0.5, 0.4
    pivot = np.array([0.0, 0.0, 1.0])
    start = pivot + length * np.array([np.sin(theta0), 0.0, -np.cos(theta0)])
    scene = physics_bench.box_scene(folder, [
        {"name": "frame", "extents": [0.05, 0.05, 0.05], "fixed": True, "collision": "none",
         "pose": {"position": pivot.tolist()}},
        {"name": "bob", "extents": [0.04, 0.03, 0.02], "mass_kg": 0.5, "collision": "none",
         "pose": {"position": start.tolist()}},
    ], joints=[{"name": "hinge", "type": "revolute", "parent": "frame", "child": "bob", "axis_point": pivot.tolist(),
                "axis_direction": [0.0, 1.0, 0.0]}])
    bob = scene.part("bob")
    pivot_inertia = bob.inertia_kg_m2[1, 1] + bob.mass_kg * length ** 2
    period = 4.0 * np.sqrt(pivot_inertia / (bob.mass_kg * G * length)) * ellipk(np.sin(theta0 / 2) ** 2)
    points = []
    for label, h, iterations in tqdm(list(sweeps(ENGINES)), desc="pendulum", leave=False):
        engine = new_engine(scene, label, h, iterations or 50)
        steps = int(0.8 * period / h)
        energy0 = energy(engine, scene)
        times, xs, vxs, worst_energy = [0.0], [start[0]], [0.0], [0.0]

        def record(_k):
            state = engine.part_states()[1]
            times.append(engine.time)
            xs.append(state.position_m[0] - pivot[0])
            vxs.append(state.linear_m_s[0])
            worst_energy[0] = max(worst_energy[0], abs(energy(engine, scene) - energy0))

        wall, rollbacks = timed_run(engine, steps, after_step=record)
        down, up = first_crossings(np.array(times), np.array(xs), np.array(vxs))
        measured = 2.0 * (up - down) if up is not None else float("nan")
        scale = bob.mass_kg * G * length * (1 - np.cos(theta0))
        points.append(point(label, h, iterations, wall / (steps * h), period_error=abs(measured - period) / period,
                            energy_error=worst_energy[0] / scale, rollbacks=rollbacks))
        engine.close()
    return {"title": "Pendulum on a revolute joint", "analytic": f"exact period {period:.6f} s (elliptic integral), "
            f"theta0 = {theta0} rad", "error_key": "period_error", "error_label": "relative period error", "points": points}


def case_slider_spring(folder: Path, quick: bool) -> dict:
    mass, stiffness, amplitude = 0.2, 50.0, 0.01
    omega = np.sqrt(stiffness / mass)
    scene = physics_bench.box_scene(folder, [
        {"name": "rail", "extents": [0.3, 0.02, 0.02], "fixed": True, "collision": "none", "pose": {"position": [0.0, 0.0, 0.0]}},
        {"name": "slider", "extents": [0.03, 0.03, 0.03], "mass_kg": mass, "collision": "none",
         "pose": {"position": [amplitude, 0.0, 0.05]}},
    ], joints=[{"name": "slide", "type": "prismatic", "parent": "rail", "child": "slider", "axis_point": [0.0, 0.0, 0.05],
                "axis_direction": [1.0, 0.0, 0.0]}])
    duration = 0.4 if quick else 2.0
    points = []
    for label, h, iterations in tqdm(list(sweeps(ENGINES, with_iterations=False)), desc="slider spring", leave=False):
        engine = new_engine(scene, label, h, iterations or 50)
        steps = int(duration / h)
        worst = [0.0]

        def spring(_k):
            x = engine.com2world("slider")[0, 3]
            engine.apply_wrench("slider", [-stiffness * x, 0.0, 0.0], [0.0, 0.0, 0.0])

        def check(_k):
            worst[0] = max(worst[0], abs(engine.com2world("slider")[0, 3] - amplitude * np.cos(omega * engine.time)))

        wall, rollbacks = timed_run(engine, steps, spring, check)
        points.append(point(label, h, iterations, wall / duration, position_error=worst[0] / amplitude, rollbacks=rollbacks))
        engine.close()
    # the integrator itself, the spring evaluated at every RK4 stage (what a per-step wrench cannot do)
    body = RigidBody("slider", mass, scene.part("slider").inertia_kg_m2)
    from virdas_ros.core.reference_integrator import JointConstraint

    slide = np.eye(4)
    slide[:3, :3] = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # anchor z along x
    for h in STEPS_S:
        integrator = ReferenceIntegrator([body], [JointConstraint("prismatic", None, 0, slide, slide)], gravity_m_s2=[0, 0, -G])
        state = RigidState.make([[amplitude, 0.0, 0.0]])
        steps, worst, start = int(duration / h), 0.0, time.perf_counter()
        for k in range(steps):
            state = integrator.step(state, h, force_law=lambda _t, s: (-stiffness * s.positions_m * [1, 0, 0], np.zeros((1, 3))))
            worst = max(worst, abs(state.positions_m[0, 0] - amplitude * np.cos(omega * (k + 1) * h)))
        points.append(point("reference RK4, spring at RK4 stages", h, None, (time.perf_counter() - start) / duration,
                            position_error=worst / amplitude, rollbacks=0))
    return {"title": "Slider with a spring", "analytic": f"x = A cos(w t), w = {omega:.3f} rad/s, A = {amplitude} m; "
            "the spring is a wrench applied before each step (as the hand spring is)", "error_key": "position_error",
            "error_label": "max |x - x_exact| / A", "points": points}


def case_coulomb_block(folder: Path, quick: bool) -> dict:
    mu, v0, half = 0.5, 1.0, 0.01
    scene = physics_bench.box_scene(folder, [
        {"name": "block", "extents": [0.04, 0.04, 2 * half], "mass_kg": 0.1, "collision": "box", "friction": mu,
         "pose": {"position": [0.0, 0.0, half]}}], ground={"enabled": True, "friction": 1.0})
    expected = v0 ** 2 / (2 * mu * G)
    points = []
    for label, h, iterations in tqdm(list(sweeps(["bullet chain"])), desc="coulomb block", leave=False):
        engine = new_engine(scene, label, h, iterations)
        engine.step(max(1, int(0.05 / h)))  # settle on the ground
        state = engine.get_state()
        linear = state.linear_m_s.copy()
        linear[0] = [v0, 0.0, 0.0]
        x0 = state.positions_m[0, 0]
        engine.set_state(replace(state, linear_m_s=linear))
        duration = 0.3 if quick else 0.5
        wall, rollbacks = timed_run(engine, int(duration / h))
        distance = engine.com2world("block")[0, 3] - x0
        points.append(point("bullet", h, iterations, wall / duration, distance_error=abs(distance - expected) / expected,
                            distance_m=distance, rollbacks=rollbacks))
        engine.close()
    return {"title": "Block sliding on a Coulomb plane", "analytic": f"stopping distance v0^2/(2 mu g) = {expected:.5f} m "
            f"(v0 = {v0} m/s, mu = {mu}); contacts: PyBullet only (the reference engine models none)",
            "error_key": "distance_error", "error_label": "relative stopping-distance error", "points": points}


def case_spinning_body(folder: Path, quick: bool) -> dict:
    scene = physics_bench.box_scene(folder, [
        {"name": "racket", "extents": [0.02, 0.06, 0.12], "mass_kg": 0.3, "collision": "none", "pose": {"position": [0, 0, 0]}}],
        gravity_m_s2=[0.0, 0.0, 0.0])
    inertia = scene.part("racket").inertia_kg_m2
    spin0 = np.array([0.02, 10.0, 0.02])  # about the intermediate axis (part y)
    duration = 0.5 if quick else 3.0
    points = []
    for label, h, iterations in tqdm([(name, h, i) for name, h, i in sweeps(["bullet chain", "reference RK4"], False)],
                                     desc="spinning body", leave=False):
        engine = new_engine(scene, label, h, iterations or 50)
        state = engine.get_state()
        engine.set_state(replace(state, angular_rad_s=spin0[None]))
        rotation0 = engine.com2world("racket")[:3, :3]
        momentum0 = rotation0 @ inertia @ rotation0.T @ spin0
        energy0 = 0.5 * spin0 @ rotation0 @ inertia @ rotation0.T @ spin0
        worst = {"momentum": 0.0, "direction": 0.0, "energy": 0.0}
        flip = [1.0]

        def check(_k):
            rotation = engine.com2world("racket")[:3, :3]
            spin = engine.part_states()[0].angular_rad_s
            world_inertia = rotation @ inertia @ rotation.T
            momentum = world_inertia @ spin
            worst["momentum"] = max(worst["momentum"], abs(np.linalg.norm(momentum) / np.linalg.norm(momentum0) - 1))
            angle = np.arctan2(np.linalg.norm(np.cross(momentum, momentum0)), momentum @ momentum0)
            worst["direction"] = max(worst["direction"], float(angle))
            worst["energy"] = max(worst["energy"], abs(0.5 * spin @ world_inertia @ spin / energy0 - 1))
            flip[0] = min(flip[0], rotation[:, 1] @ momentum0 / np.linalg.norm(momentum0))

        wall, rollbacks = timed_run(engine, int(duration / h), after_step=check)
        points.append(point("bullet" if label.startswith("bullet") else label, h, iterations, wall / duration,
                            momentum_error=worst["momentum"], direction_error_rad=worst["direction"],
                            energy_error=worst["energy"], flipped=bool(flip[0] < -0.9), rollbacks=rollbacks))
        engine.close()
    return {"title": "Free body spinning about its intermediate axis", "analytic": "angular momentum (magnitude, direction) and "
            "kinetic energy conserved; the intermediate axis flips (tennis-racket effect)", "error_key": "momentum_error",
            "error_label": "relative angular momentum error", "points": points}


def chain_scene(folder: Path, ratio: float, links: int = 10):
    parts = [{"name": "anchor", "extents": [0.02, 0.02, 0.02], "fixed": True, "collision": "none",
              "pose": {"position": [0, 0, 1.0]}}]
    joints = []
    for i in range(links):
        mass = 0.01 * (ratio if i % 2 else 1.0)
        parts.append({"name": f"link{i}", "extents": [0.1, 0.02, 0.02], "mass_kg": mass, "collision": "none",
                      "pose": {"position": [0.05 + 0.1 * i, 0.0, 1.0]}})
        joints.append({"name": f"j{i}", "type": "revolute", "parent": "anchor" if i == 0 else f"link{i - 1}", "child": f"link{i}",
                       "axis_point": [0.1 * i, 0.0, 1.0], "axis_direction": [0.0, 1.0, 0.0]})
    sub = folder / f"chain{int(ratio)}"
    sub.mkdir(exist_ok=True)
    return physics_bench.box_scene(sub, parts, joints=joints)


def case_chain(folder: Path, quick: bool) -> dict:
    duration = 0.2 if quick else 0.5
    points = []
    jobs = [(ratio, label, h, iterations) for ratio in (1, 100, 1000)
            for label, h, iterations in sweeps(ENGINES) if h >= 5e-4 and (h >= 1e-3 or label != "reference RK4")]
    scenes = {ratio: chain_scene(folder, ratio) for ratio in (1, 100, 1000)}
    for ratio, label, h, iterations in tqdm(jobs, desc="10-link chain", leave=False):
        engine = new_engine(scenes[ratio], label, h, iterations or 50)
        worst = [0.0, 0.0]

        def check(k):
            if k % 5 == 0:
                errors = engine.joint_errors().values()
                worst[0] = max(worst[0], max(e[0] for e in errors))
                worst[1] = max(worst[1], max(e[1] for e in errors))

        wall, rollbacks = timed_run(engine, int(duration / h), after_step=check)
        points.append(point(label, h, iterations, wall / duration, mass_ratio=ratio, joint_gap_m=worst[0],
                            joint_gap_rad=worst[1], rollbacks=rollbacks))
        engine.close()
    return {"title": "10-link chain, alternating masses (ratio 1, 100, 1000), falling from horizontal",
            "analytic": "joint gap 0 (revolute joints)", "error_key": "joint_gap_m", "error_label": "largest joint gap [m]",
            "series_key": "mass_ratio", "points": points}


def peg_scene(clearance_m: float) -> LoadedScene:
    """The shipped peg-in-hole scene with the peg over the hole and its radius set for the diametral clearance."""
    scene = load_scene(SCENES / "peg_in_hole.yaml")
    parts = []
    for part in scene.parts:
        if part.name == "peg":
            pose = part.spec.part2world.copy()
            pose[:3, 3] = [0.0, 0.0, 0.020 + 0.015 + 0.0005]
            collision = replace(part.spec.collision, radius_m=0.0052 - clearance_m / 2, height_m=0.030)
            part = LoadedPart(replace(part.spec, part2world=pose, collision=collision), part.mesh, part.mass_kg, part.com_part_m,
                              part.inertia_kg_m2)
        parts.append(part)
    return LoadedScene(scene.spec, tuple(parts))


def case_peg(folder: Path, quick: bool) -> dict:
    duration = 0.4 if quick else 0.8
    points = []
    seated_z = 0.010 + 0.015
    jobs = [(clearance, h, iterations) for clearance in (4e-4, 1e-4) for _, h, iterations in sweeps(["bullet chain"])]
    scenes = {clearance: peg_scene(clearance) for clearance in (4e-4, 1e-4)}
    for clearance, h, iterations in tqdm(jobs, desc="peg insertion", leave=False):
        engine = new_engine(scenes[clearance], "bullet chain", h, iterations)
        penetration = [0.0]

        def push(_k):
            engine.apply_wrench("peg", [0.3, 0.0, -1.0], [0.0, 0.002, 0.0])  # down, and against the wall

        def check(k):
            if k % 4 == 0:
                for c in pybullet.getContactPoints(physicsClientId=engine.client):
                    penetration[0] = max(penetration[0], -c[8])

        wall, rollbacks = timed_run(engine, int(duration / h), push, check)
        depth_error = engine.com2world("peg")[2, 3] - seated_z
        points.append(point("bullet", h, iterations, wall / duration, clearance_m=clearance, depth_error_m=abs(depth_error),
                            seated=bool(abs(depth_error) < 5e-4), jammed=bool(depth_error > 5e-4), penetration_m=penetration[0],
                            rollbacks=rollbacks))
        engine.close()
    return {"title": "Peg insertion (1 N down, 0.3 N sideways, 10 mm deep hole)", "analytic": "seated: the peg end on the hole "
            "bottom; penetration 0", "error_key": "penetration_m", "error_label": "largest penetration [m]",
            "series_key": "clearance_m", "points": points}


def case_stiff_spring(folder: Path, quick: bool) -> dict:
    mass = 0.01
    scene = physics_bench.box_scene(folder, [
        {"name": "part", "extents": [0.01, 0.01, 0.01], "mass_kg": mass, "collision": "none",
         "pose": {"position": [0.01, 0, 0]}}],
        gravity_m_s2=[0.0, 0.0, 0.0])
    steps = 150 if quick else 400
    body = RigidBody("part", mass, scene.part("part").inertia_kg_m2)

    def stable_engine(label: str, h: float, stiffness: float) -> bool:
        engine = new_engine(scene, label, h)
        peak = [0.0]

        def spring(_k):
            engine.apply_wrench("part", -stiffness * engine.com2world("part")[:3, 3], np.zeros(3))

        def check(k):
            if k >= steps - 100:
                peak[0] = max(peak[0], float(np.linalg.norm(engine.com2world("part")[:3, 3])))

        _, rollbacks = timed_run(engine, steps, spring, check)
        engine.close()
        return rollbacks == 0 and peak[0] <= 0.015

    def stable_stages(h: float, stiffness: float) -> bool:
        integrator = ReferenceIntegrator([body], gravity_m_s2=[0, 0, 0])
        state = RigidState.make([[0.01, 0.0, 0.0]])
        for _ in range(steps):
            state = integrator.step(state, h, force_law=lambda _t, s: (-stiffness * s.positions_m, np.zeros((1, 3))))
            if not np.all(np.isfinite(state.positions_m)) or np.linalg.norm(state.positions_m) > 0.015:
                return False
        return True

    points = []
    jobs = [(label, h) for label in ("bullet", "reference RK4", "reference RK4, spring at RK4 stages") for h in STEPS_S]
    for label, h in tqdm(jobs, desc="stiff spring", leave=False):
        clamp = stiffness_limit(mass, h)
        low, high = -10.0, 5.0  # log2 of C / (m / h^2)
        start = time.perf_counter()
        for _ in range(7 if quick else 9):
            middle = 0.5 * (low + high)
            stiffness = 2.0 ** middle * mass / h ** 2
            if label == "bullet":
                ok = stable_engine("bullet chain", h, stiffness)
            elif label == "reference RK4":
                ok = stable_engine("reference RK4", h, stiffness)
            else:
                ok = stable_stages(h, stiffness)
            low, high = (middle, high) if ok else (low, middle)
        largest = 2.0 ** low * mass / h ** 2
        points.append(point(label, h, 50 if label == "bullet" else None, (time.perf_counter() - start) / (steps * h * 9),
                            largest_stable_n_per_m=largest, clamp_n_per_m=clamp, ratio_to_clamp=largest / clamp,
                            bracket_floor=bool(low <= -10.0 + 1e-9)))
    return {"title": "Stiff drag spring on a 10 g part", "analytic": f"clamp C <= {STIFFNESS_SAFETY_FACTOR:g} m/h^2 "
            "(virdas_ros.core.stiffness); symplectic Euler is stable below 4 m/h^2, RK4 with the force at its stages below "
            "8 m/h^2, RK4 with the force held over the step is never strictly stable", "error_key": "ratio_to_clamp",
            "error_label": "largest stable C / clamp", "points": points}


def mechanism_drag(label: str, rate_hz: float, seconds: float, seed: int = 3, engine_options: dict | None = None,
                   scene: LoadedScene | None = None) -> dict:
    """Vigorous dragging of the mechanism: every moving part pushed at ~5 g and spun at ~50 rad/s^2 (random, new every
    20 ms), with the hand's damping of 10 /s; the damping is part of the applied wrench, as the hand spring's is."""
    scene = scene or load_scene(SCENES / "mechanism.yaml")
    extra = dict(engine_options or {})
    if ENGINES[label]["engine"] == "reference":
        extra.setdefault("contacts", "ignore")
    engine = new_engine(scene, label, 1.0 / rate_hz, **extra)
    rng = np.random.default_rng(seed)
    moving = [p for p in scene.parts if not p.spec.fixed and p.mass_kg > 0]
    hold = max(1, int(0.02 * rate_hz))
    wrenches = {}
    inertias = {p.name: (p.mass_kg, p.inertia_kg_m2) for p in moving}
    worst = [0.0, 0.0]

    def drag(k):
        if k % hold == 0:
            for part in moving:
                wrenches[part.name] = (rng.normal(size=3) * 5 * G * part.mass_kg,
                                       rng.normal(size=3) * 50.0 * float(np.max(np.linalg.eigvalsh(part.inertia_kg_m2))))
        for state in engine.part_states():  # the hand's damping (10 /s) keeps the random walk of the speeds bounded
            if state.name in wrenches:
                force, torque = wrenches[state.name]
                part = inertias[state.name]
                rotation = engine.com2world(state.name)[:3, :3]
                engine.apply_wrench(state.name, force - DRAG_DAMPING_1_S * part[0] * state.linear_m_s,
                                    torque - DRAG_DAMPING_1_S * rotation @ part[1] @ rotation.T @ state.angular_rad_s)

    def check(k):
        if k % 10 == 0:
            errors = engine.joint_errors().values()
            worst[0] = max(worst[0], max(e[0] for e in errors))
            worst[1] = max(worst[1], max(e[1] for e in errors))

    steps = int(seconds * rate_hz)
    wall, rollbacks = timed_run(engine, steps, drag, check)
    contacts = len(engine.contacts().records) if ENGINES[label]["engine"] == "bullet" else 0
    engine.close()
    return {"cost_s_per_s": wall / seconds, "real_time_factor": seconds / wall, "drift_m": worst[0], "drift_rad": worst[1],
            "rollbacks": rollbacks, "contacts_at_end": contacts}


def case_mechanism(folder: Path, quick: bool) -> dict:
    seconds = 1.0 if quick else 10.0
    points = []
    jobs = [(label, rate) for label in ("bullet chain", "bullet projection") for rate in (250, 500, 1000, 2000)]
    jobs += [("bullet projection (numpy)", 1000)]  # the baseline of the compiled kernel, in the same run
    jobs += [("reference RK4", rate) for rate in (500, 1000)]
    for label, rate in tqdm(jobs, desc="mechanism drag", leave=False):
        duration = seconds if label != "reference RK4" else min(seconds, 2.0)
        result = mechanism_drag(label, rate, duration)
        points.append(point(label, 1.0 / rate, 50 if label.startswith("bullet") else None, result.pop("cost_s_per_s"),
                            seconds=duration, **result))
    return {"title": f"Mechanism (8 moving parts, all joint types) under vigorous dragging, {seconds:g} s",
            "analytic": "joint drift 0; target <= 0.1 mm and 0.1 deg at real-time rate (reference: contacts ignored, 2 s)",
            "error_key": "drift_m", "error_label": "largest joint drift [m]", "points": points}


def case_ablation(folder: Path, quick: bool) -> dict:
    """Model only what a scene needs: each simplification switched off in turn."""
    seconds = 0.5 if quick else 2.0
    design = "bullet projection"
    rows = []
    scene = load_scene(SCENES / "mechanism.yaml")

    def run_mechanism(variant: str, setup=None, **options):
        engine_options = dict(options)
        result = None
        if setup is None:
            result = mechanism_drag(design, 1000, seconds, engine_options=engine_options, scene=scene)
        else:  # a patched engine: set up, then drag
            original = BulletEngine.__init__

            def patched(self, *args, **kwargs):
                original(self, *args, **kwargs)
                setup(self)
            BulletEngine.__init__ = patched
            try:
                result = mechanism_drag(design, 1000, seconds, engine_options=engine_options, scene=scene)
            finally:
                BulletEngine.__init__ = original
        rows.append({"variant": variant, **result})

    def contacts_on_joints(engine):
        for record in engine._joints.values():
            engine._set_collision(record, enabled=True)

    steps = ["baseline: joints replace mated contacts, scene shapes", "contacts kept on jointed pairs",
             "convex hulls for every part"]
    for variant in tqdm(steps, desc="ablation", leave=False):
        if variant == steps[0]:
            run_mechanism(variant)
        elif variant == steps[1]:
            run_mechanism(variant, setup=contacts_on_joints)
        else:
            run_mechanism(variant, collision_override="hull")
    # collision shapes on the peg over its hole (0.4 mm clearance): compound boxes + cylinder vs exact mesh block + hull peg
    for variant in ("compound boxes + cylinder", "exact mesh block + hull peg"):
        peg = peg_scene(4e-4)
        if variant.startswith("exact"):
            shapes = {"block": "mesh", "peg": "hull"}
            exact_parts = tuple(LoadedPart(replace(p.spec, collision=replace(p.spec.collision, shape=shapes[p.name])),
                                           p.mesh, p.mass_kg, p.com_part_m, p.inertia_kg_m2) for p in peg.parts)
            peg = LoadedScene(peg.spec, exact_parts)
        engine = BulletEngine(peg)
        wall, rollbacks = timed_run(engine, int(seconds * 1000),
                                    lambda _k: engine.apply_wrench("peg", [0.0, 0.0, -1.0], np.zeros(3)))
        depth_error = engine.com2world("peg")[2, 3] - (0.010 + 0.015)
        rows.append({"variant": f"peg: {variant}", "cost_s_per_s": wall / seconds, "real_time_factor": seconds / wall,
                     "depth_error_m": float(depth_error), "seated": bool(abs(depth_error) < 5e-4), "rollbacks": rollbacks})
        engine.close()
    # idle parts asleep or not: 100 boxes resting on the ground
    sub = folder / "idle"
    sub.mkdir(exist_ok=True)
    idle_scene = physics_bench.many_parts_scene(sub, 100)
    for sleeping in (False, True):
        engine = BulletEngine(idle_scene, joint_design=DEFAULT_JOINT_DESIGN)
        if sleeping:
            for body in engine.bodies:
                pybullet.changeDynamics(body.body_id, -1, activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING,
                                        physicsClientId=engine.client)
        start_positions = np.array([s.position_m for s in engine.part_states()])
        duration = seconds
        wall, rollbacks = timed_run(engine, int(duration * 1000))
        moved = np.max(np.linalg.norm(np.array([s.position_m for s in engine.part_states()]) - start_positions, axis=1))
        rows.append({"variant": f"100 idle boxes, sleeping {'enabled' if sleeping else 'disabled'} ({DEFAULT_JOINT_DESIGN})",
                     "cost_s_per_s": wall / duration, "real_time_factor": duration / wall, "idle_drift_m": float(moved),
                     "rollbacks": rollbacks})
        engine.close()
    return {"title": "Model only what a scene needs (ablation)", "rows": rows}


def case_profile(folder: Path, quick: bool) -> dict:
    """Where a projection-design step of the mechanism goes (cProfile, 1 kHz, dragged)."""
    import cProfile
    import pstats

    scene = load_scene(SCENES / "mechanism.yaml")
    engine = BulletEngine(scene, joint_design="projection")
    steps = 300 if quick else 1000
    for part in ("arm", "slider", "shaft", "puck"):
        engine.apply_wrench(part, [0.5, 0.5, 0.0], [0.0, 0.0, 0.0])
    engine.step(20)
    profiler = cProfile.Profile()
    start = time.perf_counter()
    profiler.enable()
    for _ in range(steps):
        engine.step()
    profiler.disable()
    wall = time.perf_counter() - start
    stats = pstats.Stats(profiler)
    # (function, where it is defined: a file name's end, or "~" for a built-in) -> the row's label
    wanted = {("stepSimulation", "~"): "PyBullet stepSimulation (Bullet's own step)",
              ("applyExternalForce", "~"): "PyBullet applyExternalForce (the held parts' forces)",
              ("read_project_write", "step_kernel.py"): "step_kernel.py: state read, joint projection, write-back "
                                                         "and guard test (one compiled call)",
              ("_step_physical", "engine.py"): "engine.py: _step_physical (Bullet's step, the forces, the compiled "
                                                "call and its own Python)",
              ("_check_guard", "engine.py"): "engine.py: the guard's diagnosis (only after a failed test)"}
    rows = []
    for (filename, _, function), (_, _, _, cumulative, _) in stats.stats.items():
        label = next((text for (name, where), text in wanted.items() if filename.endswith(where)
                      and function in (name, f"<built-in method pybullet.{name}>")), None)
        if label is not None:
            rows.append({"part": label, "us_per_step": 1e6 * cumulative / steps})
    rows.append({"part": "whole step (profiled)", "us_per_step": 1e6 * wall / steps})
    engine.close()
    return {"title": "Profile of a projection-design step (mechanism, 1 kHz; profiler overhead included)", "rows": rows}


def case_loop_cost(folder: Path, quick: bool) -> dict:
    """The engine step and the physics node's tick against Bullet's own step (bench/loop_cost.py)."""
    import loop_cost

    case = loop_cost.measure(quick)
    case["rows"] = [{("variant" if key == "scene" else key): value for key, value in row.items()} for row in case["rows"]]
    return case


def case_web_view(folder: Path, quick: bool) -> dict:
    """The live view's cost to the physics (bench/web_view_bench.py)."""
    import web_view_bench

    return web_view_bench.measure(rounds=1 if quick else 2, folder=folder)


CASES = {
    "loop_cost": case_loop_cost,
    "pendulum": case_pendulum, "slider_spring": case_slider_spring, "coulomb_block": case_coulomb_block,
    "spinning_body": case_spinning_body, "chain": case_chain, "peg": case_peg, "stiff_spring": case_stiff_spring,
    "mechanism": case_mechanism, "ablation": case_ablation, "sleeping": sleeping_bench.case_sleeping, "profile": case_profile,
    "step_scene": step_bench.case_step_scene, "web_view": case_web_view,
}


# --- plots and report -----------------------------------------------------------------------
def plot_case(name: str, case: dict) -> str | None:
    key = case.get("error_key")
    if key is None:
        return None
    figure, axis = plt.subplots(figsize=(6.0, 4.0))
    series_key = case.get("series_key")
    groups: dict[str, list[dict]] = {}
    for p in case["points"]:
        label = p["engine"] + (f", {series_key.replace('_', ' ')} {p[series_key]:g}" if series_key else "")
        groups.setdefault(label, []).append(p)
    for label, group in groups.items():
        steps = sorted([p for p in group if p["iterations"] in (None, 50)], key=lambda p: -p["timestep_s"])
        xs = [p["cost_s_per_s"] for p in steps]
        ys = [max(p[key], 1e-16) if np.isfinite(p[key]) else np.nan for p in steps]
        line, = axis.loglog(xs, ys, marker="o", label=label)
        for p, x, y in zip(steps, xs, ys):
            axis.annotate(f"{p['rate_hz']:.0f}", (x, y), fontsize=6)
        others = [p for p in group if p["iterations"] not in (None, 50)]
        for p in others:
            axis.loglog(p["cost_s_per_s"], max(p[key], 1e-16), marker="x", color=line.get_color(), linestyle="none")
            axis.annotate(f"{p['iterations']} it", (p["cost_s_per_s"], max(p[key], 1e-16)), fontsize=6)
    axis.axvline(1.0, color="grey", linestyle=":", linewidth=0.8)
    axis.set_xlabel("cost: wall time per simulated second [s/s] (left of the dotted line: faster than real time)")
    axis.set_ylabel(case["error_label"])
    axis.set_title(case["title"], fontsize=9)
    axis.legend(fontsize=6)
    axis.xaxis.label.set_size(7)
    figure.tight_layout()
    path = BENCH / f"bench_{name}.png"
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path.name


def fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(value)
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e6:
        return str(int(value))
    if isinstance(value, float):
        return "nan" if math.isnan(value) else "inf" if math.isinf(value) else f"{value:.3g}"
    return str(value)


def table(rows: list[dict], keys: list[str]) -> list[str]:
    lines = ["| " + " | ".join(k.replace("_", " ") for k in keys) + " |", "|" + "---|" * len(keys)]
    for row in rows:
        lines.append("| " + " | ".join(fmt(row.get(k, "")) for k in keys) + " |")
    return lines


def pareto(points: list[dict], key: str) -> list[dict]:
    """The points no other point beats in both cost and error."""
    finite = [p for p in points if np.isfinite(p[key])]
    return [p for p in finite if not any(q["cost_s_per_s"] <= p["cost_s_per_s"] and q[key] <= p[key]
                                         and (q["cost_s_per_s"] < p["cost_s_per_s"] or q[key] < p[key]) for q in finite)]


def choose(mechanism: dict) -> dict:
    """The rule: among (design, rate) within the drift target at >= 1.5x real time on the mechanism, the highest rate
    (stiffer springs allowed, finer contacts), ties to the smaller drift; else the fastest within the target at >= 1x;
    else the fastest within the target at any speed; else the most accurate one at >= 1x."""
    candidates = [p for p in mechanism["points"] if p["engine"] in ("bullet chain", "bullet projection")]
    within = [p for p in candidates
              if p["drift_m"] <= DRIFT_TARGET_M and p["drift_rad"] <= DRIFT_TARGET_RAD and p["rollbacks"] == 0]
    fast = [p for p in within if p["real_time_factor"] >= 1.5]
    real_time = [p for p in within if p["real_time_factor"] >= 1.0]
    if fast:
        best = max(fast, key=lambda p: (p["rate_hz"], -p["drift_m"]))
        why = "within the drift target at >= 1.5x real time, the highest rate"
    elif real_time:
        best = max(real_time, key=lambda p: (p["real_time_factor"], -p["drift_m"]))
        why = "within the drift target at >= 1x real time (no headroom of 1.5x), the fastest"
    elif within:
        best = max(within, key=lambda p: (p["real_time_factor"], -p["drift_m"]))
        why = ("the drift target is the project's; nothing meets it in real time, so the fastest configuration that meets it "
               "(the node lags real time and warns when it cannot keep up)")
    else:
        runs = [p for p in candidates if p["real_time_factor"] >= 1.0 and p["rollbacks"] == 0]
        best = min(runs or candidates, key=lambda p: p["drift_m"])
        why = "no configuration meets the drift target: the most accurate one at >= 1x real time"
    return {"design": best["engine"].split()[-1], "rate_hz": best["rate_hz"], "why": why, "point": best}


def load_sentence(results: dict) -> str:
    """What else ran on the machine: the 1-minute load average at the start and the end of the run."""
    load = results.get("load_average_1min")
    if not load:
        return "The machine's load during the run was not recorded."
    return (f"Load average (1 min) {load['start']:.2f} at the start and {load['end']:.2f} at the end of the run, on "
            f"{os.cpu_count()} CPUs: above about 1, other jobs shared the CPUs and real-time factors are pessimistic.")


def write_report(results: dict, total_s: float, quick: bool) -> str:
    lines = ["# Benchmark suite: speed against error", "",
             f"Produced by `make bench` (`.venv/bin/python bench/run_all.py{' --quick' if quick else ''}`) in {total_s:.0f} s on "
             f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, PyBullet "
             f"{pybullet.getAPIVersion()}. Cost = wall time per simulated second (< 1: faster than real time); the machine is "
             "shared, so compare within a table rather than across runs. Every figure is in `results.json`. "
             "PyBullet settings: the project's (50 solver iterations, no substeps) unless a row says otherwise; "
             "1/240 s is PyBullet's own default step. " + load_sentence(results), ""]
    for name, case in results["cases"].items():
        lines += [f"## {case['title']}", ""]
        if "analytic" in case:
            lines += [f"Reference: {case['analytic']}.", ""]
        if case.get("run_alone"):
            alone = case["run_alone"]
            lines += [f"This case was run on its own (`{alone['command']}`, {case['wall_s']:.0f} s) at a load average (1 min) "
                      f"of {alone['load_average_1min']['start']:.2f} at its start and {alone['load_average_1min']['end']:.2f} "
                      f"at its end, on {os.cpu_count()} CPUs.", ""]
        if case.get("plot"):
            lines += [f"![{name}]({case['plot']})", ""]
        if "points" in case:
            keys = ["engine", "rate_hz", "iterations", "cost_s_per_s"] + [
                k for k in case["points"][0] if k not in ("engine", "timestep_s", "rate_hz", "iterations", "cost_s_per_s")]
            if case.get("series_key"):
                keys.insert(1, keys.pop(keys.index(case["series_key"])))
            lines += table(case["points"], keys) + [""]
            if case["error_key"] in HIGHER_IS_BETTER:
                lines += [f"({case['error_label']}: larger is better; no Pareto front.)", ""]
                continue
            series = case.get("series_key")
            for value in sorted({p[series] for p in case["points"]}) if series else [None]:
                group = [p for p in case["points"] if series is None or p[series] == value]
                front = pareto(group, case["error_key"])
                lines += ["Pareto front (" + case["error_label"] + (f", {series.replace('_', ' ')} {value:g}" if series else "")
                          + "): " + ", ".join(
                              f"{p['engine']} {p['rate_hz']:.0f} Hz"
                              + (f" {p['iterations']} it" if p["iterations"] not in (None, 50) else "")
                              for p in sorted(front, key=lambda p: p["cost_s_per_s"])) + ".", ""]
        else:
            keys = case.get("columns") or sorted({k for row in case["rows"] for k in row},
                                                 key=lambda k: (k not in ("variant", "part"), k))
            lines += table(case["rows"], keys) + [""]
            if case.get("note"):
                lines += [case["note"], ""]
    choice = results["choice"]
    lines += ["## Choice of the default joint design and rate", "", choose.__doc__.replace("\n    ", " "), "",
              f"**Chosen: {choice['design']} at {choice['rate_hz']:.0f} Hz** ({choice['why']}): drift "
              f"{choice['point']['drift_m']:.3g} m / {math.degrees(choice['point']['drift_rad']):.3g} deg, "
              f"{choice['point']['real_time_factor']:.2f}x real time. The code's defaults: DEFAULT_JOINT_DESIGN = "
              f"{DEFAULT_JOINT_DESIGN!r}"
              + ("" if choice["design"] == DEFAULT_JOINT_DESIGN else " (disagrees with this run: revisit)")
              + ".", ""]
    lines += ["## Targets", ""] + results["targets"] + [""]
    return "\n".join(lines)


def targets(results: dict) -> list[str]:
    lines = []
    loop = results["cases"].get("loop_cost")
    for row in (loop or {}).get("rows", []):
        if row.get("target") is not None:
            lines.append(f"- **Engine step on {row['variant']}: {row['engine_over_bare']:.2f}x Bullet's own step** (median per "
                         f"step, {row['engine_step_us']:.0f} against {row['bare_step_us']:.0f} us; target {row['target']:g}x: "
                         f"{'reached' if row['engine_within_target'] else 'missed'}); the node's tick "
                         f"{row['tick_over_bare']:.1f}x ({row['tick_real_time_load']:.2f} of each simulated ms).")
    mech = results["cases"].get("mechanism")
    if mech:
        at_rate = [p for p in mech["points"]
                   if p["engine"] in ("bullet chain", "bullet projection") and p["real_time_factor"] >= 1.0]
        ok = [p for p in at_rate if p["drift_m"] <= DRIFT_TARGET_M and p["drift_rad"] <= DRIFT_TARGET_RAD]
        for label in ("bullet chain", "bullet projection", "bullet projection (numpy)"):
            p1k = next((p for p in mech["points"] if p["engine"] == label and p["rate_hz"] == 1000), None)
            if p1k:
                if p1k["drift_m"] <= DRIFT_TARGET_M and p1k["drift_rad"] <= DRIFT_TARGET_RAD:
                    drift_verdict = "reached"
                else:
                    drift_verdict = f"missed by {max(p1k['drift_m'] / DRIFT_TARGET_M, p1k['drift_rad'] / DRIFT_TARGET_RAD):.1f}x"
                speed_verdict = "reached" if p1k["real_time_factor"] >= 1 else "missed"
                lines.append(f"- {label} at 1 kHz: drift {p1k['drift_m']:.3g} m / {math.degrees(p1k['drift_rad']):.3g} deg "
                             f"(target 1e-4 m / 0.1 deg: {drift_verdict}), "
                             f"{p1k['real_time_factor']:.2f}x real time ({speed_verdict}).")
        lines.append("- **Joint drift <= 0.1 mm and 0.1 deg over the dragging at a rate run at least in real time: "
                     + ("reached** by " + ", ".join(f"{p['engine']} {p['rate_hz']:.0f} Hz ({p['real_time_factor']:.2f}x)"
                                                    for p in ok)
                        if ok else "missed**") + ".")
    pend = results["cases"].get("pendulum")
    if pend:
        p = next((p for p in pend["points"] if p["engine"] == "reference RK4" and abs(p["timestep_s"] - 1e-3) < 1e-12), None)
        if p:
            lines.append(f"- **Pendulum period error with the reference integrator at 1 ms: {p['period_error']:.2g}** "
                         f"(target 1e-6: {'reached' if p['period_error'] <= PERIOD_TARGET else 'missed'}).")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke check; the report says so)")
    parser.add_argument("--only", nargs="*", choices=sorted(CASES),
                        help="run these cases only; the others keep their figures from results.json and the report's "
                             "header stays the full run's")
    parser.add_argument("--report-only", action="store_true", help="rewrite report.md and the plots from results.json")
    args = parser.parse_args(argv)
    results_path = BENCH / "results.json"
    if args.report_only:
        results = json.loads(results_path.read_text(encoding="utf-8"))
        for name, case in results["cases"].items():
            case["plot"] = plot_case(name, case)
        results["choice"] = choose(results["cases"]["mechanism"])
        results["targets"] = targets(results)
        results_path.write_text(json.dumps(results, indent=1, default=float), encoding="utf-8")
        (BENCH / "report.md").write_text(write_report(results, results["wall_s"], results["quick"]), encoding="utf-8")
        return 0
    started = time.perf_counter()
    load_at_start = os.getloadavg()[0]
    previous = {}
    if args.only and results_path.exists():
        previous = json.loads(results_path.read_text(encoding="utf-8"))
    cases = dict(previous.get("cases", {}))  # the cases not run keep their figures
    names = args.only or list(CASES)
    with tempfile.TemporaryDirectory() as tmp:
        for name in tqdm(names, desc="bench"):
            folder = Path(tmp) / name
            folder.mkdir()
            case_started, case_load = time.perf_counter(), os.getloadavg()[0]
            cases[name] = CASES[name](folder, args.quick)
            cases[name]["wall_s"] = time.perf_counter() - case_started
            if args.only:  # run apart from the full run the report's header describes: say when and under what load
                cases[name]["run_alone"] = {"command": "bench/run_all.py" + (" --quick" if args.quick else "")
                                            + " --only " + " ".join(names),
                                            "load_average_1min": {"start": case_load, "end": os.getloadavg()[0]}}
            cases[name]["plot"] = plot_case(name, cases[name])
    ordered = {name: cases[name] for name in CASES if name in cases}
    total_s = time.perf_counter() - started
    results = {"quick": args.quick, "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
               "cases": ordered, "load_average_1min": {"start": load_at_start, "end": os.getloadavg()[0]}, "wall_s": total_s}
    if previous:  # the header stays the full run's: its duration, load and mode
        results.update({key: previous[key] for key in ("quick", "machine", "load_average_1min", "wall_s") if key in previous})
    if "mechanism" in ordered:
        results["choice"] = choose(ordered["mechanism"])
    results["targets"] = targets(results)
    results_path.write_text(json.dumps(results, indent=1, default=float), encoding="utf-8")
    if "choice" in results:
        (BENCH / "report.md").write_text(write_report(results, results["wall_s"], results["quick"]), encoding="utf-8")
    print(f"bench: {total_s:.0f} s; report in {BENCH / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
