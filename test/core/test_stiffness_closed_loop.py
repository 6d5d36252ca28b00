"""Closed-loop tests: the stiffness controller drives a simulated rigid body after a moving hand."""

import math

import numpy as np
import pytest

from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.geometry import Pose
from virdas_ros.testing.point_mass import PrismaticSlide, RigidBodySim
from virdas_ros.core.stiffness import (
    ExperienceUpdated,
    FreeMotion,
    StiffnessConfig,
    StiffnessController,
    WrenchCommand,
    WrongDirection,
)
from scipy.spatial.transform import Rotation

TIMESTEP_S = 1.0 / 240.0
IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])


def _min_jerk(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def reach_profile(t_s: float) -> float:
    """0 -> 1 -> 0 every 3 s: a 1 s minimum-jerk reach, 0.5 s hold, 1 s back, 0.5 s hold."""
    phase = t_s % 3.0
    if phase < 1.0:
        return _min_jerk(phase)
    if phase < 1.5:
        return 1.0
    if phase < 2.5:
        return 1.0 - _min_jerk(phase - 1.5)
    return 0.0


def sphere_inertia_kg_m2(mass_kg: float) -> float:
    radius_m = (3 * mass_kg / (4 * math.pi * 2700.0)) ** (1 / 3)
    return 0.4 * mass_kg * radius_m**2


def run_closed_loop(controller, body, hand_start, hand_offset_m, hand_rotvec_rad, constrained, free_motion, duration_s):
    """Step hand -> controller -> body; returns the list of (step, command) for every update."""
    controller.grasp("part", body.mass_kg, body.inertia_kg_m2, body.pose, hand_start, constrained, 0.0)
    history = []
    for step in range(1, int(duration_s / TIMESTEP_S) + 1):
        t_s = step * TIMESTEP_S
        s = reach_profile(t_s)
        hand = Pose(hand_start.position_m + s * hand_offset_m,
                    (Rotation.from_rotvec(s * hand_rotvec_rad) * Rotation.from_quat(hand_start.quat_xyzw)).as_quat())
        command: WrenchCommand = controller.update(t_s, hand, body.pose, body.twist, constrained, free_motion)
        history.append((step, command))
        body.step(command.force_world_n, command.torque_world_nm, TIMESTEP_S)
    return history


def commits(history, spring):
    """(step, event) of every ExperienceUpdated of one spring, in order."""
    return [(step, event) for step, command in history for event in command.events
            if isinstance(event, ExperienceUpdated) and event.spring == spring]


MASSES_KG = [0.01, 0.1, 1.0, 10.0]


@pytest.mark.parametrize("mass_kg", MASSES_KG)
def test_free_part_reaches_the_band_for_force_and_torque(mass_kg: float) -> None:
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=TIMESTEP_S))
    body = RigidBodySim(mass_kg, sphere_inertia_kg_m2(mass_kg), Pose(np.zeros(3), IDENTITY_XYZW))
    hand_start = Pose(np.array([0.4, 0.0, 0.1]), IDENTITY_XYZW)
    history = run_closed_loop(controller, body, hand_start, np.array([0.2, 0.1, 0.05]), np.array([0.0, 0.3, 0.6]),
                              False, None, 12.0)
    force_commits, torque_commits = commits(history, "force"), commits(history, "torque")
    assert force_commits and torque_commits
    print(f"\nfree {mass_kg} kg: force in band (settled) after {force_commits[0][0]} steps "
          f"(C = {force_commits[0][1].stiffness:.4g} N/m; final {force_commits[-1][1].stiffness:.4g} N/m after "
          f"{force_commits[-1][0]} steps), torque after {torque_commits[0][0]} steps "
          f"(Cs = {torque_commits[0][1].stiffness:.4g} N m/rad)")
    # every settled stiffness went into the part's history and the table
    assert controller.history("part").h1_n_per_m == pytest.approx(force_commits[-1][1].stiffness, rel=1e-12)
    assert controller.history("part").hs1_nm_per_rad == pytest.approx(torque_commits[-1][1].stiffness, rel=1e-12)
    row = controller.table.row(mass_kg)
    assert (row.n1, row.ns1) == (len(force_commits), len(torque_commits))
    assert row.n2 == 0 and row.ns2 == 0  # never constrained: no constrained stiffness to average in
    # after settling, every evaluated update of the last reach is in the band, and the part follows the hand
    last_cycle = [c for step, c in history if step * TIMESTEP_S > 9.0]
    evaluated = [c.state.force.band for c in last_cycle if c.state.force.band != "not_evaluated"]
    assert evaluated and set(evaluated) == {"in"}
    final = history[-1][1].state
    assert np.linalg.norm(final.elongation_world_m) < 0.01 * 0.2
    assert not final.force.clamp_active


@pytest.mark.parametrize("mass_kg", MASSES_KG)
def test_constrained_part_on_a_loaded_slide_reaches_the_band(mass_kg: float) -> None:
    table = ExperienceTable()
    controller = StiffnessController(table, StiffnessConfig(timestep_s=TIMESTEP_S))
    default_c2 = table.force_stiffness_n_per_m(mass_kg, True)
    # the slide resists with a spring load three times the default stiffness, and friction:
    # with the default stiffness the part would move only 1/4 of the commanded displacement
    slide = PrismaticSlide(np.array([1.0, 0.0, 0.0]), load_stiffness_n_per_m=3.0 * default_c2, friction_coefficient=0.2)
    body = RigidBodySim(mass_kg, sphere_inertia_kg_m2(mass_kg), Pose(np.zeros(3), IDENTITY_XYZW), slide)
    hand_start = Pose(np.array([0.4, 0.0, 0.1]), IDENTITY_XYZW)
    free_motion = FreeMotion(np.array([[1.0, 0.0, 0.0]]), np.zeros((0, 3)))
    history = run_closed_loop(controller, body, hand_start, np.array([0.2, 0.1, 0.0]), np.zeros(3),
                              True, free_motion, 12.0)
    force_commits = commits(history, "force")
    assert force_commits
    step, event = force_commits[0]
    print(f"\nconstrained {mass_kg} kg: force in band (settled) after {step} steps "
          f"(C = {event.stiffness:.4g} N/m = {event.stiffness / default_c2:.3g} x default C2; final "
          f"{force_commits[-1][1].stiffness / default_c2:.3g} x after {force_commits[-1][0]} steps)")
    # the band needs C / (C + k_load) >= 0.8, i.e. C >= 4 k_load = 12 x the default
    assert event.stiffness >= 12.0 * default_c2
    assert controller.history("part").h2_n_per_m == pytest.approx(force_commits[-1][1].stiffness, rel=1e-12)
    row = table.row(mass_kg)
    assert row.n2 == len(force_commits) and row.c2_n_per_m > default_c2
    assert row.n1 == 0  # the part never had a free-space stiffness
    assert not any(isinstance(e, WrongDirection) for _, c in history for e in c.events)


def test_pushing_across_the_slide_is_the_wrong_direction_not_a_soft_spring() -> None:
    mass_kg = 1.0
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=TIMESTEP_S))
    slide = PrismaticSlide(np.array([1.0, 0.0, 0.0]), friction_coefficient=0.2)
    body = RigidBodySim(mass_kg, sphere_inertia_kg_m2(mass_kg), Pose(np.zeros(3), IDENTITY_XYZW), slide)
    hand_start = Pose(np.array([0.4, 0.0, 0.1]), IDENTITY_XYZW)
    free_motion = FreeMotion(np.array([[1.0, 0.0, 0.0]]), np.zeros((0, 3)))
    history = run_closed_loop(controller, body, hand_start, np.array([0.02, 0.2, 0.0]), np.array([0.0, 0.0, 0.5]),
                              True, free_motion, 3.0)
    start_c2 = controller.table.force_stiffness_n_per_m(mass_kg, True)
    wrong = [e for _, c in history for e in c.events if isinstance(e, WrongDirection)]
    assert {e.spring for e in wrong} == {"force", "torque"}
    assert all(e.free_fraction < 0.5 for e in wrong)
    # the stiffness is not raised against the joint
    assert history[-1][1].state.force.stiffness == pytest.approx(start_c2, rel=1e-12)
    assert not any(isinstance(e, ExperienceUpdated) for _, c in history for e in c.events)


def test_sideways_motion_without_a_basis_is_the_wrong_direction() -> None:
    """No free-motion basis given: the slide deflects a diagonal push; the part moves ~orthogonally."""
    mass_kg = 0.1
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=TIMESTEP_S))
    slide = PrismaticSlide(np.array([1.0, 0.0, 0.0]))
    body = RigidBodySim(mass_kg, sphere_inertia_kg_m2(mass_kg), Pose(np.zeros(3), IDENTITY_XYZW), slide)
    hand_start = Pose(np.zeros(3), IDENTITY_XYZW)
    history = run_closed_loop(controller, body, hand_start, np.array([0.1, 0.25, 0.0]), np.zeros(3), True, None, 1.0)
    bands = [c.state.force.band for _, c in history]
    assert "wrong_direction" in bands
    assert any(isinstance(e, WrongDirection) and e.spring == "force" for _, c in history for e in c.events)
