"""Tests of the stiffness controller core: spring law, selection rule, band tuning, clamp, events, bad input."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError, StiffnessError
from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.geometry import Pose, as_unit_quaternion
from virdas_ros.testing.point_mass import RigidBodySim
from virdas_ros.core.stiffness import (
    ExperienceUpdated,
    FreeMotion,
    HardToAssemble,
    PartHistory,
    StiffnessConfig,
    StiffnessController,
    WrongDirection,
    clamp_coupling,
    evaluate_band,
    rotation_displacement_rotvec,
    select_stiffness,
    smallest_principal_inertia_kg_m2,
    spring_force_n,
    stiffness_limit,
    torsion_torque_nm,
)

IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])
ORIGIN = Pose(np.zeros(3), IDENTITY_XYZW)
ZERO_TWIST = np.zeros(6)


def at(position_m, rotvec_rad=(0.0, 0.0, 0.0)) -> Pose:
    return Pose(np.asarray(position_m, dtype=float), Rotation.from_rotvec(rotvec_rad).as_quat())


def quiet_config(**overrides) -> StiffnessConfig:
    """No damping, no tuning, no clamp: the bare spring law."""
    values = dict(damping_ratio=0.0, tuning_enabled=False, clamp_enabled=False, timestep_s=0.01)
    values.update(overrides)
    return StiffnessConfig(**values)


# -- the paper's selection rule, branch by branch ----------------------------------------


@pytest.mark.parametrize(
    ("same", "other", "expected", "history_same", "source"),
    [
        (120.0, 0.0, 120.0, 120.0, "history"),  # H_same != 0: use it
        (120.0, 50.0, 120.0, 120.0, "history"),  # H_same wins over H_other
        (0.0, 50.0, 50.0, 50.0, "other_history"),  # H_same == 0, H_other != 0: use H_other, H_same := it
        (0.0, 0.0, 7.0, 7.0, "table"),  # both 0: table, H_same := it
    ],
)
def test_select_stiffness_rule(same, other, expected, history_same, source) -> None:
    selection = select_stiffness(same, other, 7.0)
    assert (selection.history_same, selection.source) == (history_same, source)
    assert selection.stiffness == pytest.approx(expected, rel=1e-12)
    assert selection.history_other == other  # never changed


MASS_KG = 1.0


@pytest.mark.parametrize(
    ("constrained", "before", "expected_force", "after", "source"),
    [
        # free space: (1) H1 != 0 -> use H1
        (False, PartHistory(100.0, 200.0, 1.0, 2.0), 100.0, PartHistory(100.0, 200.0, 1.0, 2.0), "history"),
        # free space: (2) H1 == 0, H2 != 0 -> use H2, set H1 = H2
        (False, PartHistory(0.0, 200.0, 0.0, 2.0), 200.0, PartHistory(200.0, 200.0, 2.0, 2.0), "other_history"),
        # free space: (3) both 0 -> table C1, set H1
        (False, PartHistory(), "C1", "H1=C1", "table"),
        # constrained space: (1) H2 != 0 -> use H2
        (True, PartHistory(100.0, 200.0, 1.0, 2.0), 200.0, PartHistory(100.0, 200.0, 1.0, 2.0), "history"),
        # constrained space: (2) H2 == 0, H1 != 0 -> use H1, set H2 = H1
        (True, PartHistory(100.0, 0.0, 1.0, 0.0), 100.0, PartHistory(100.0, 100.0, 1.0, 1.0), "other_history"),
        # constrained space: (3) both 0 -> table C2, set H2
        (True, PartHistory(), "C2", "H2=C2", "table"),
    ],
)
def test_grasp_applies_the_selection_rule_to_force_and_torsion(constrained, before, expected_force, after, source) -> None:
    table = ExperienceTable()
    row = table.row(MASS_KG)
    controller = StiffnessController(table, quiet_config())
    controller.set_history("r", PartHistory(**vars(before)))
    state = controller.grasp("r", MASS_KG, 0.01, ORIGIN, ORIGIN, constrained, 0.0)
    if expected_force == "C1":
        expected_force, after = row.c1_n_per_m, PartHistory(row.c1_n_per_m, 0.0, row.cs1_nm_per_rad, 0.0)
    elif expected_force == "C2":
        expected_force, after = row.c2_n_per_m, PartHistory(0.0, row.c2_n_per_m, 0.0, row.cs2_nm_per_rad)
    expected_torque = after.hs2_nm_per_rad if constrained else after.hs1_nm_per_rad
    assert state.force.stiffness == pytest.approx(expected_force, rel=1e-12)
    assert state.torque.stiffness == pytest.approx(expected_torque, rel=1e-12)
    assert state.force.source == source and state.torque.source == source
    assert state.constrained is constrained
    assert controller.history("r") == after


def test_a_new_part_gets_the_table_value_and_keeps_it_as_history_on_regrasp() -> None:
    table = ExperienceTable()
    table.record_force(0.5, 33.0, 0.0)
    controller = StiffnessController(table, quiet_config())
    state = controller.grasp("new", 0.5, 0.001, ORIGIN, ORIGIN, False, 0.0)
    assert state.force.stiffness == pytest.approx(33.0, rel=1e-12)
    assert controller.release() == controller.history("new")
    assert controller.grasped_part is None
    table.record_force(0.5, 99.0, 0.0)  # the table moves on; the part's history does not
    state = controller.grasp("new", 0.5, 0.001, ORIGIN, ORIGIN, False, 1.0)
    assert state.force.source == "history" and state.force.stiffness == pytest.approx(33.0, rel=1e-12)


def test_entering_constrained_space_during_a_grasp_selects_for_that_space() -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    controller.set_history("r", PartHistory(h1_n_per_m=80.0, hs1_nm_per_rad=0.5))
    controller.grasp("r", MASS_KG, 0.01, ORIGIN, ORIGIN, False, 0.0)
    state = controller.update(0.01, ORIGIN, ORIGIN, ZERO_TWIST, True).state
    assert (state.constrained, state.force.source) == (True, "other_history")
    assert state.force.stiffness == pytest.approx(80.0, rel=1e-12)
    assert controller.history("r").h2_n_per_m == pytest.approx(80.0, rel=1e-12)
    state = controller.update(0.02, ORIGIN, ORIGIN, ZERO_TWIST, False).state
    assert not state.constrained and state.force.stiffness == pytest.approx(80.0, rel=1e-12)


# -- the spring law ----------------------------------------------------------------------


def test_force_is_stiffness_times_hand_displacement_while_the_part_is_at_its_grasp_pose() -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    controller.set_history("r", PartHistory(h1_n_per_m=250.0, hs1_nm_per_rad=3.0))
    part = at([1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
    hand_at_grasp = at([0.5, 0.0, 1.0], [0.0, 0.4, 0.0])
    controller.grasp("r", MASS_KG, 0.01, part, hand_at_grasp, False, 0.0)
    p0_m = np.array([0.02, -0.01, 0.03])
    k0_theta0 = np.array([0.0, 0.0, 0.3])
    hand = Pose(hand_at_grasp.position_m + p0_m,
                (Rotation.from_rotvec(k0_theta0) * hand_at_grasp.rotation()).as_quat())
    command = controller.update(0.01, hand, part, ZERO_TWIST, False)
    np.testing.assert_allclose(command.force_world_n, 250.0 * p0_m, rtol=1e-12)
    np.testing.assert_allclose(command.torque_world_nm, 3.0 * k0_theta0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(command.state.elongation_world_m, p0_m, rtol=1e-12)


def test_the_spring_pulls_the_part_toward_its_grasp_pose_moved_with_the_hand() -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    controller.set_history("r", PartHistory(h1_n_per_m=100.0, hs1_nm_per_rad=2.0))
    controller.grasp("r", MASS_KG, 0.01, ORIGIN, at([0.3, 0.0, 0.0]), False, 0.0)
    hand = at([0.3, 0.1, 0.0], [0.0, 0.0, 0.5])
    part_now = at([0.0, 0.04, 0.0], [0.0, 0.0, 0.2])
    command = controller.update(0.01, hand, part_now, ZERO_TWIST, False)
    np.testing.assert_allclose(command.force_world_n, 100.0 * np.array([0.0, 0.06, 0.0]), atol=1e-12)
    np.testing.assert_allclose(command.torque_world_nm, 2.0 * np.array([0.0, 0.0, 0.3]), atol=1e-12)


def test_the_spring_is_handed_out_before_the_update_ends_and_is_the_one_it_returns() -> None:
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.001, spring_in_physics=True))
    controller.set_history("r", PartHistory(h1_n_per_m=100.0, hs1_nm_per_rad=2.0))
    controller.grasp("r", MASS_KG, 0.01, ORIGIN, at([0.3, 0.0, 0.0]), False, 0.0)
    springs: list = []
    for k in range(1, 4):
        hand = at([0.3, 0.01 * k, 0.0], [0.0, 0.0, 0.1 * k])
        command = controller.update(0.01 * k, hand, ORIGIN, ZERO_TWIST, False, on_spring=springs.append)
        spring = springs[-1]
        assert len(springs) == k
        np.testing.assert_array_equal(spring.target_position_m, command.target_position_m)
        np.testing.assert_array_equal(spring.target_quat_xyzw, command.target_quat_xyzw)
        np.testing.assert_array_equal(spring.hand_velocity_m_s, command.hand_velocity_m_s)
        np.testing.assert_array_equal(spring.hand_angular_velocity_rad_s, command.hand_angular_velocity_rad_s)
        assert (spring.force_stiffness_n_per_m, spring.force_damping_n_s_per_m) == (
            command.state.force.stiffness_used, command.state.force.damping)
        assert (spring.torque_stiffness_nm_per_rad, spring.torque_damping_nm_s_per_rad) == (
            command.state.torque.stiffness_used, command.state.torque.damping)
    with pytest.raises(InputError):  # bad data: no spring from it
        controller.update(0.05, at([np.nan, 0.0, 0.0]), ORIGIN, ZERO_TWIST, False, on_spring=springs.append)
    assert len(springs) == 3


def test_the_spring_known_before_the_part_state_is_the_updates_own_unless_the_part_changes_space() -> None:
    """``spring_for`` (the hand pose and the grasp alone) gives the spring ``update`` then sends, bit for bit, while
    the part stays in its space, whatever the part's state and the tuning do; changes nothing; and is the old
    space's spring at an update that finds the part in a space of another stiffness."""
    config = StiffnessConfig(timestep_s=0.001, spring_in_physics=True, clamp_enabled=False)
    history = PartHistory(h1_n_per_m=100.0, hs1_nm_per_rad=2.0, h2_n_per_m=300.0, hs2_nm_per_rad=5.0)
    controllers = [StiffnessController(ExperienceTable(), config) for _ in range(2)]  # the second never asked early
    for controller in controllers:
        controller.set_history("r", history)
    assert controllers[0].spring_for(0.01, ORIGIN) is None  # nothing grasped
    for controller in controllers:
        controller.grasp("r", MASS_KG, 0.01, ORIGIN, at([0.3, 0.0, 0.0]), False, 0.0)
    rng = np.random.default_rng(4)
    for k in range(1, 80):
        hand = at([0.3 + 0.02 * math.sin(0.2 * k), rng.normal(0.0, 0.005), 0.0], rng.normal(0.0, 0.05, 3))
        part = at(rng.normal(0.0, 0.003, 3), rng.normal(0.0, 0.02, 3))
        early = controllers[0].spring_for(0.01 * k, hand)
        assert early is not None and early.same_as(controllers[0].spring_for(0.01 * k, hand))
        springs: list = []
        commands = [c.update(0.01 * k, hand, part, ZERO_TWIST, False, on_spring=springs.append) for c in controllers]
        assert early.same_as(springs[0]) and springs[1].same_as(springs[0])
        np.testing.assert_array_equal(commands[0].force_world_n, commands[1].force_world_n)
    assert controllers[0].spring_for(0.01 * 79, hand) is None  # a time update refuses
    assert controllers[0].spring_for(1.0, at([math.nan, 0.0, 0.0])) is None  # a pose update refuses
    early = controllers[0].spring_for(1.0, hand)
    springs = []
    controllers[0].update(1.0, hand, ORIGIN, ZERO_TWIST, True, on_spring=springs.append)  # enters constrained space
    assert springs[0].force_stiffness_n_per_m == pytest.approx(300.0)  # H2, the constrained space's
    assert early.force_stiffness_n_per_m != springs[0].force_stiffness_n_per_m  # the free space's (tuned from 100)
    np.testing.assert_array_equal(early.target_position_m, springs[0].target_position_m)
    held_wrench = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.001))
    held_wrench.grasp("r", MASS_KG, 0.01, ORIGIN, ORIGIN, False, 0.0)
    assert held_wrench.spring_for(0.01, ORIGIN) is None  # no spring in the physics: nothing to send early


def test_rotation_displacement_is_the_short_way_and_sign_invariant() -> None:
    then = Rotation.from_rotvec([0.2, -0.1, 0.4])
    now = Rotation.from_rotvec([0.0, 0.0, math.radians(350.0)]) * then
    rotvec = rotation_displacement_rotvec(now.as_quat(), then.as_quat())
    np.testing.assert_allclose(rotvec, [0.0, 0.0, -math.radians(10.0)], atol=1e-12)
    np.testing.assert_allclose(rotation_displacement_rotvec(-now.as_quat(), then.as_quat()), rotvec, atol=1e-12)
    np.testing.assert_allclose(torsion_torque_nm(2.0, rotvec), 2.0 * rotvec)
    np.testing.assert_allclose(spring_force_n(3.0, np.array([1.0, 2.0, 3.0])), [3.0, 6.0, 9.0])


def test_damping_acts_on_the_velocity_of_the_target_relative_to_the_part() -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config(damping_ratio=0.5))
    controller.set_history("r", PartHistory(h1_n_per_m=400.0, hs1_nm_per_rad=1.0))
    controller.grasp("r", 2.0, 0.01, ORIGIN, ORIGIN, False, 0.0)
    part_twist = np.array([0.0, 0.0, 0.3, 0.1, 0.0, 0.0])  # (omega, v)
    command = controller.update(0.01, at([0.002, 0.0, 0.0], [0.0, 0.0, 0.01]), ORIGIN, part_twist, False)
    damping = 2 * 0.5 * math.sqrt(400.0 * 2.0)
    assert command.state.force.damping == pytest.approx(damping)
    np.testing.assert_allclose(command.force_world_n, 400.0 * np.array([0.002, 0, 0]) + damping * np.array([0.2 - 0.1, 0, 0]))
    torque_damping = 2 * 0.5 * math.sqrt(1.0 * 0.01)
    np.testing.assert_allclose(command.torque_world_nm, [0, 0, 0.01 + torque_damping * (1.0 - 0.3)], atol=1e-12)


# -- passivity -----------------------------------------------------------------------------


def _random_closed_path(rng: np.random.Generator, steps: int, fraction: float = 1.0):
    """A smooth closed curve (Fourier, 3 harmonics) for translation (|P| <= 0.1 m) and rotation (|phi| <= 2 rad)."""
    s = np.linspace(0.0, fraction, steps + 1)[:, None]
    k = np.arange(1, 4)[None, :]

    def curve(scale: float) -> np.ndarray:
        a, b = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        dense = np.linspace(0.0, 1.0, 2001)[:, None]
        norm = np.max(np.linalg.norm(np.sin(2 * np.pi * dense * k) @ a + (np.cos(2 * np.pi * dense * k) - 1) @ b, axis=1))
        return (np.sin(2 * np.pi * s * k) @ a + (np.cos(2 * np.pi * s * k) - 1) @ b) * scale / norm

    return curve(0.1), curve(2.0)


def _work_on_hand_j(seed: int, steps: int, fraction: float, damping_ratio: float = 0.0):
    """Work done by the spring on the hand (trapezoid rule) with the part held fixed, and the final potential."""
    rng = np.random.default_rng(seed)
    translation_m, rotvec_rad = _random_closed_path(rng, steps, fraction)
    stiffness, torsion = 300.0, 2.0
    controller = StiffnessController(ExperienceTable(), quiet_config(damping_ratio=damping_ratio, timestep_s=1e-3))
    controller.set_history("held", PartHistory(h1_n_per_m=stiffness, hs1_nm_per_rad=torsion))
    hand_rotation_at_grasp = Rotation.from_rotvec(rng.normal(size=3))
    hand_position_at_grasp = rng.normal(size=3)
    part = at(rng.normal(size=3), rng.normal(size=3))
    controller.grasp("held", 1.0, 0.01, part, Pose(hand_position_at_grasp, hand_rotation_at_grasp.as_quat()), False, 0.0)
    forces, torques, rotations = [np.zeros(3)], [np.zeros(3)], [hand_rotation_at_grasp]
    for i in range(1, steps + 1):
        rotation = Rotation.from_rotvec(rotvec_rad[i]) * hand_rotation_at_grasp
        command = controller.update(i * 1e-3, Pose(hand_position_at_grasp + translation_m[i], rotation.as_quat()),
                                    part, ZERO_TWIST, False)
        forces.append(command.force_world_n)
        torques.append(command.torque_world_nm)
        rotations.append(rotation)
    work_j = 0.0
    for i in range(steps):
        # the hand feels the reaction -F, -tau
        work_j -= 0.5 * (forces[i] + forces[i + 1]) @ (translation_m[i + 1] - translation_m[i])
        work_j -= 0.5 * (torques[i] + torques[i + 1]) @ (rotations[i + 1] * rotations[i].inv()).as_rotvec()
    potential_j = 0.5 * stiffness * translation_m[-1] @ translation_m[-1] + 0.5 * torsion * rotvec_rad[-1] @ rotvec_rad[-1]
    energy_scale_j = 0.5 * stiffness * 0.1**2 + 0.5 * torsion * 2.0**2
    return work_j, potential_j, energy_scale_j


# The spring has the potential U = Cf |P0|^2 / 2 + Cs theta0^2 / 2 (theta0 < pi): tau . omega = Cs theta0
# dtheta0/dt because the rotation axis k0 is fixed by the rotation. So the work the spring does on the hand is
# -(U_end - U_start): zero over any closed path. The trapezoid rule is exact for the linear spring and has an
# O(steps^-2) error for the rotation; at 2000 steps it is ~1e-8 of the energy scale; the tolerance is 1e-6.
PASSIVITY_TOLERANCE = 1e-6


@pytest.mark.parametrize("seed", range(8))
def test_spring_is_passive_no_net_work_over_a_closed_hand_loop(seed: int) -> None:
    work_j, potential_j, energy_scale_j = _work_on_hand_j(seed, 2000, 1.0)
    assert potential_j == pytest.approx(0.0, abs=1e-20)
    assert abs(work_j) <= PASSIVITY_TOLERANCE * energy_scale_j


@pytest.mark.parametrize("seed", range(4))
def test_work_on_an_open_path_is_minus_the_stored_energy(seed: int) -> None:
    work_j, potential_j, energy_scale_j = _work_on_hand_j(seed, 2000, 0.37)
    assert potential_j > 100 * PASSIVITY_TOLERANCE * energy_scale_j
    assert abs(work_j + potential_j) <= PASSIVITY_TOLERANCE * energy_scale_j


def test_damping_dissipates_over_a_closed_loop() -> None:
    work_j, _, energy_scale_j = _work_on_hand_j(0, 2000, 1.0, damping_ratio=0.7)
    assert work_j < -1000 * PASSIVITY_TOLERANCE * energy_scale_j


# -- stability clamp -----------------------------------------------------------------------


def _step_matrix(s: float, d: float) -> np.ndarray:
    """Semi-implicit Euler on x'' = -(C x + D x')/m in units of h: s = C h^2/m, d = D h/m."""
    return np.array([[1.0 - s, 1.0 - d], [-s, 1.0 - d]])


def test_derived_clamp_region_is_stable_and_the_undamped_limit_is_four() -> None:
    spectral_radius = lambda s, d: max(abs(np.linalg.eigvals(_step_matrix(s, d))))  # noqa: E731
    for s in np.linspace(0.01, 1.0, 25):  # C <= c m / h^2 with c = 1
        for d in np.linspace(0.01, 1.0, 25):  # D <= m / h
            assert spectral_radius(s, d) < 1.0
    assert spectral_radius(1.0, 1.0) == pytest.approx(0.0, abs=1e-7)  # dead-beat corner
    assert spectral_radius(3.99, 0.0) == pytest.approx(1.0)  # undamped: marginal below 4 m / h^2 ...
    assert spectral_radius(4.01, 0.0) > 1.0  # ... and unstable above
    assert spectral_radius(2.0, 1.01) > 1.0  # s + 2 d < 4 is necessary
    assert spectral_radius(1.9, 1.0) < 1.0


def test_clamp_coupling_limits_and_reports() -> None:
    gains = clamp_coupling(1e6, 0.7, 0.01, 0.01)
    assert gains.stiffness == pytest.approx(stiffness_limit(0.01, 0.01)) == pytest.approx(100.0)
    assert gains.stiffness_clamped and gains.clamp_active
    assert gains.damping == pytest.approx(min(2 * 0.7 * math.sqrt(100.0 * 0.01), 0.01 / 0.01))
    soft = clamp_coupling(10.0, 0.7, 1.0, 0.01)
    assert soft.stiffness == pytest.approx(10.0, rel=1e-12) and not soft.clamp_active
    assert soft.damping == pytest.approx(2 * 0.7 * math.sqrt(10.0))
    unclamped = clamp_coupling(1e6, 0.7, 0.01, 0.01, clamp=False)
    assert unclamped.stiffness == pytest.approx(1e6, rel=1e-12) and not unclamped.clamp_active


def _hold_against_a_step(mass_kg: float, timestep_s: float, stiffness: float, clamp: bool, steps: int,
                         substeps: int = 1, damping_ratio: float = 0.7):
    """A part grasped with ``stiffness``, hand displaced 5 cm and held: returns the body and the last state."""
    config = StiffnessConfig(timestep_s=timestep_s, clamp_enabled=clamp, tuning_enabled=False, damping_ratio=damping_ratio)
    controller = StiffnessController(ExperienceTable(), config)
    controller.set_history("light", PartHistory(h1_n_per_m=stiffness, hs1_nm_per_rad=stiffness * 1e-3))
    inertia = 1e-3 * mass_kg
    body = RigidBodySim(mass_kg, inertia, ORIGIN)
    controller.grasp("light", mass_kg, inertia, body.pose, ORIGIN, False, 0.0)
    hand = at([0.05, 0.0, 0.0], [0.0, 0.0, 0.3])
    state = None
    for i in range(1, steps + 1):
        command = controller.update(i * timestep_s, hand, body.pose, body.twist, False)
        state = command.state
        body.step(command.force_world_n, command.torque_world_nm, timestep_s, substeps)
    return body, state


def test_clamp_keeps_a_ten_gram_part_stable_at_ten_milliseconds() -> None:
    # 1000 N/m on 10 g at h = 10 ms: C h^2 / m = 10 > 4, so the explicit spring diverges
    with pytest.raises(StiffnessError, match="non-finite wrench for part 'light'.*the coupling has diverged"):
        _hold_against_a_step(0.01, 0.01, 1000.0, clamp=False, steps=2000)
    body, state = _hold_against_a_step(0.01, 0.01, 1000.0, clamp=False, steps=20)
    assert np.linalg.norm(body.position_m) > 1.0  # 5 cm commanded, metres after 20 steps
    body, state = _hold_against_a_step(0.01, 0.01, 1000.0, clamp=True, steps=200)
    assert state.force.clamp_active and state.torque.clamp_active
    assert state.force.stiffness_used == pytest.approx(100.0)
    assert state.force.stiffness == pytest.approx(1000.0, rel=1e-12)
    np.testing.assert_allclose(body.position_m, [0.05, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(body.rotation.as_rotvec(), [0.0, 0.0, 0.3], atol=1e-9)


@pytest.mark.parametrize("mass_kg", [1e-3, 1e-2, 1.0, 100.0])
@pytest.mark.parametrize("timestep_s", [1e-3, 1e-2, 2e-2])
@pytest.mark.parametrize("substeps", [1, 10])
def test_clamped_coupling_is_stable_for_any_mass_step_and_stiffness(mass_kg, timestep_s, substeps) -> None:
    """An absurd requested stiffness, a semi-implicit (substeps=1) or zero-order-hold (10) integrator."""
    body, state = _hold_against_a_step(mass_kg, timestep_s, 1e12, clamp=True, steps=300, substeps=substeps)
    assert state.force.clamp_active
    np.testing.assert_allclose(body.position_m, [0.05, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(body.velocity_m_per_s, 0.0, atol=1e-6)


def test_clamp_uses_the_longer_measured_update_interval() -> None:
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.001, tuning_enabled=False))
    controller.set_history("r", PartHistory(h1_n_per_m=1e6, hs1_nm_per_rad=1.0))
    controller.grasp("r", 1.0, 0.01, ORIGIN, ORIGIN, False, 0.0)
    state = controller.update(0.02, ORIGIN, ORIGIN, ZERO_TWIST, False).state
    assert state.timestep_s == pytest.approx(0.02)
    assert state.force.stiffness_used == pytest.approx(1.0 / 0.02**2)


# -- band logic ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("actual", "status"),
    [
        ([0.8, 0.0, 0.0], "in"),  # exactly 0.8: inside
        ([1.1, 0.0, 0.0], "in"),  # exactly 1.1: inside
        ([1.0, 0.3, 0.0], "in"),  # sideways drift does not count in beta
        ([0.79, 0.0, 0.0], "below"),
        ([0.0, 0.0, 0.0], "below"),  # blocked, no way to know the direction is wrong: too soft
        ([-1.0, 0.0, 0.0], "below"),  # recoiling: too soft
        ([1.11, 0.0, 0.0], "above"),
        ([0.1, 1.0, 0.0], "wrong_direction"),  # moved, but orthogonally
        ([0.2, 0.2, 0.0], "below"),  # moved too little to tell
    ],
)
def test_band_status(actual, status) -> None:
    evaluation = evaluate_band(np.array([1.0, 0.0, 0.0]), np.array(actual), 0.005)
    assert evaluation.status == status
    assert evaluation.alpha == pytest.approx(1.0, rel=1e-12)
    assert evaluation.ratio == pytest.approx(actual[0], rel=1e-12, abs=1e-15)


def test_band_not_evaluated_when_the_hand_barely_moved() -> None:
    evaluation = evaluate_band(np.array([0.004, 0.0, 0.0]), np.array([0.1, 0.0, 0.0]), 0.005)
    assert evaluation.status == "not_evaluated" and math.isnan(evaluation.ratio)
    assert evaluate_band(np.zeros(3), np.zeros(3), 0.0).status == "not_evaluated"


def test_band_with_a_free_motion_basis_projects_or_flags_the_command() -> None:
    axis = np.array([[1.0, 0.0, 0.0]])
    # 30 deg off the axis: alpha is the free part of the command, the part follows it
    command = np.array([math.cos(math.pi / 6), math.sin(math.pi / 6), 0.0]) * 0.1
    evaluation = evaluate_band(command, np.array([0.1 * math.cos(math.pi / 6), 0.0, 0.0]), 0.005, axis)
    assert evaluation.status == "in" and evaluation.ratio == pytest.approx(1.0)
    assert evaluation.free_fraction == pytest.approx(math.cos(math.pi / 6))
    # across the joint: wrong direction, however the part moved
    across = evaluate_band(np.array([0.01, 0.1, 0.0]), np.zeros(3), 0.005, axis)
    assert across.status == "wrong_direction" and across.free_fraction < 0.5
    # no free motion at all
    assert evaluate_band(np.array([0.0, 0.1, 0.0]), np.zeros(3), 0.005, np.zeros((0, 3))).status == "wrong_direction"


# -- tuning in the controller --------------------------------------------------------------


def _drive(controller, part_gain: float, t_start: float, t_end: float, step_s: float = 0.01,
           constrained: bool = False, direction=(1.0, 0.0, 0.0), free_motion=None):
    """Hand at 0.1 m/s along ``direction``; the part moves ``part_gain`` times the hand. Returns the commands."""
    direction = np.asarray(direction, dtype=float)
    commands = []
    for i in range(round(t_start / step_s) + 1, round(t_end / step_s) + 1):
        t_s = i * step_s
        hand = at(0.1 * t_s * direction)
        part = at(part_gain * 0.1 * t_s * direction)
        commands.append(controller.update(t_s, hand, part, ZERO_TWIST, constrained, free_motion))
    return commands


def _tuning_controller(**overrides) -> StiffnessController:
    config = StiffnessConfig(timestep_s=0.01, **overrides)
    controller = StiffnessController(ExperienceTable(), config)
    controller.set_history("r", PartHistory(h1_n_per_m=100.0, h2_n_per_m=0.0, hs1_nm_per_rad=1.0))
    controller.grasp("r", MASS_KG, 0.01, ORIGIN, ORIGIN, False, 0.0)
    return controller


def test_below_the_band_raises_the_stiffness_once_per_window() -> None:
    controller = _tuning_controller()
    commands = _drive(controller, 0.5, 0.0, 1.0)
    stiffnesses = [c.state.force.stiffness for c in commands]
    changes = [(round(c.state.t_s, 2), c.state.force.stiffness) for prev, c in zip(commands, commands[1:])
               if c.state.force.stiffness != prev.state.force.stiffness]
    assert stiffnesses[0] == pytest.approx(100.0, rel=1e-12)
    first_evaluated = next(c for c in commands if c.state.force.band != "not_evaluated")
    assert first_evaluated.state.force.band == "below" and first_evaluated.state.force.ratio == pytest.approx(0.5)
    # the first evaluation (hand moved 5 mm) raises by 1.5, then one raise per 0.3 s window
    assert len(changes) >= 3
    assert [s for _, s in changes] == pytest.approx([100.0 * 1.5**k for k in range(1, len(changes) + 1)])
    assert all(b - a >= 0.3 - 1e-9 for (a, _), (b, _) in zip(changes, changes[1:]))
    assert not any(c.events for c in commands)


def test_above_the_band_lowers_the_stiffness() -> None:
    controller = _tuning_controller()
    commands = _drive(controller, 1.5, 0.0, 0.2)
    assert commands[-1].state.force.band == "above"
    assert commands[-1].state.force.stiffness == pytest.approx(80.0)


def test_below_the_band_at_the_clamp_reports_the_limit() -> None:
    controller = _tuning_controller()
    controller.release()
    controller.set_history("r", PartHistory(h1_n_per_m=1e4, hs1_nm_per_rad=1.0))  # = m / h^2 at h = 10 ms
    controller.grasp("r", MASS_KG, 0.01, ORIGIN, ORIGIN, False, 0.0)
    commands = _drive(controller, 0.5, 0.0, 0.2)
    assert commands[-1].state.force.at_limit
    assert commands[-1].state.force.stiffness == pytest.approx(1e4, rel=1e-12)


def test_staying_in_the_band_commits_the_stiffness_once() -> None:
    controller = _tuning_controller()
    commands = _drive(controller, 1.0, 0.0, 2.0)
    commits = [(c.state.t_s, e) for c in commands for e in c.events if isinstance(e, ExperienceUpdated)]
    assert len(commits) == 1
    t_commit, event = commits[0]
    first_in_band = next(c.state.t_s for c in commands if c.state.force.band == "in")
    assert t_commit - first_in_band == pytest.approx(0.5 - 0.01)  # 0.5 s of in-band evaluations
    assert (event.spring, event.constrained, event.part_name) == ("force", False, "r")
    assert event.stiffness == pytest.approx(100.0, rel=1e-12)
    assert controller.history("r").h1_n_per_m == pytest.approx(100.0, rel=1e-12)
    row = controller.table.row(MASS_KG)
    default = ExperienceTable().row(MASS_KG)
    # the paper's update of the record: C1 with the settled value, C2 skipped as the part has none
    assert row.c1_n_per_m == pytest.approx(100.0, rel=1e-12) and row.n1 == 1
    assert (row.c2_n_per_m, row.n2) == (default.c2_n_per_m, 0)
    assert event.row == row


def test_an_out_of_band_evaluation_restarts_the_settle_time() -> None:
    controller = _tuning_controller(tuning_enabled=True)
    commands = _drive(controller, 1.0, 0.0, 0.4) + _drive(controller, 0.0, 0.4, 0.41)
    assert commands[-1].state.force.in_band_time_s == pytest.approx(0.0, abs=1e-12)
    assert commands[-2].state.force.in_band_time_s > 0.3


def test_commit_averages_in_the_other_space_stiffness_when_the_part_has_one() -> None:
    controller = _tuning_controller()
    controller.release()
    controller.set_history("r", PartHistory(h1_n_per_m=100.0, h2_n_per_m=400.0, hs1_nm_per_rad=1.0))
    controller.grasp("r", MASS_KG, 0.01, ORIGIN, ORIGIN, False, 0.0)
    controller.table.record_force(MASS_KG, 300.0, 1000.0)  # n1 = n2 = 1
    commands = _drive(controller, 1.0, 0.0, 1.0)
    assert any(isinstance(e, ExperienceUpdated) for c in commands for e in c.events)
    row = controller.table.row(MASS_KG)
    assert (row.c1_n_per_m, row.n1) == (pytest.approx((300.0 + 100.0) / 2), 2)
    assert (row.c2_n_per_m, row.n2) == (pytest.approx((1000.0 + 400.0) / 2), 2)


def test_wrong_direction_emits_one_event_and_keeps_the_stiffness() -> None:
    controller = _tuning_controller()
    free_motion = FreeMotion(translation_basis_world=np.array([[1.0, 0.0, 0.0]]))
    commands = _drive(controller, 0.0, 0.0, 1.0, direction=(0.0, 1.0, 0.0), free_motion=free_motion)
    events = [e for c in commands for e in c.events]
    assert len(events) == 1 and isinstance(events[0], WrongDirection)
    assert events[0].spring == "force" and events[0].free_fraction == pytest.approx(0.0)
    np.testing.assert_allclose(events[0].commanded_direction_world, [0.0, 1.0, 0.0])
    assert commands[-1].state.force.band == "wrong_direction"
    assert commands[-1].state.force.stiffness == pytest.approx(100.0, rel=1e-12)


def test_tuning_off_keeps_the_stiffness() -> None:
    controller = _tuning_controller(tuning_enabled=False)
    commands = _drive(controller, 0.5, 0.0, 1.0)
    assert [c.state.force.stiffness for c in commands] == pytest.approx([100.0] * len(commands), rel=1e-12)
    assert commands[-1].state.force.band == "below"


def test_torsion_spring_is_tuned_on_angles() -> None:
    controller = _tuning_controller()
    for i in range(1, 31):
        t_s = i * 0.01
        hand = at([0.0, 0.0, 0.0], [0.0, 0.0, 1.0 * t_s])
        part = at([0.0, 0.0, 0.0], [0.0, 0.0, 0.3 * t_s])
        state = controller.update(t_s, hand, part, ZERO_TWIST, False).state
    assert state.torque.band == "below"
    assert state.torque.ratio == pytest.approx(0.3)
    assert state.torque.commanded == pytest.approx(0.3)
    assert state.torque.stiffness == pytest.approx(1.5)
    assert state.force.band == "not_evaluated"


# -- maximum assembly force ----------------------------------------------------------------


def test_force_above_the_maximum_flags_hard_to_assemble_once_per_exceedance() -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    controller.set_history("bolt", PartHistory(h2_n_per_m=1000.0, hs2_nm_per_rad=1.0))
    controller.grasp("bolt", MASS_KG, 0.01, ORIGIN, ORIGIN, True, 0.0, max_force_n=50.0)
    part = at([0.0, 0.0, 0.0])
    events = []
    for i, x in enumerate([0.01, 0.06, 0.07, 0.02, 0.08], start=1):
        events.append(controller.update(i * 0.01, at([x, 0.0, 0.0]), part, ZERO_TWIST, True).events)
    assert [len(e) for e in events] == [0, 1, 0, 0, 1]
    event = events[1][0]
    assert isinstance(event, HardToAssemble)
    assert event.part_name == "bolt" and event.max_force_n == pytest.approx(50.0, rel=1e-12)
    assert event.force_norm_n == pytest.approx(60.0)
    np.testing.assert_allclose(event.force_world_n, [60.0, 0.0, 0.0])
    np.testing.assert_allclose(event.part2world.position_m, part.position_m)
    assert event.t_s == pytest.approx(0.02)


# -- bad input -----------------------------------------------------------------------------


def _grasped() -> StiffnessController:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    controller.grasp("r", MASS_KG, 0.01, ORIGIN, ORIGIN, False, 0.0)
    return controller


@pytest.mark.parametrize(
    ("hand", "match"),
    [
        ((np.zeros(3), [0.0, 0.0, 0.0, float("nan")]), r"hand2world quaternion must be finite"),
        ((np.zeros(3), [0.0, 0.0, 0.0, 0.5]), r"hand2world quaternion must have norm 1 \(within 0.01\), got norm 0.5"),
        ((np.zeros(3), [0.0, 0.0, 0.0, 0.0]), r"got norm 0"),
        ((np.zeros(3), [0.0, 0.0, 1.0]), r"quaternion must have shape \(4,\) in xyzw order, got \(3,\)"),
        (([0.0, float("nan"), 0.0], IDENTITY_XYZW), r"hand2world position_m must be finite"),
        (([0.0, 0.0], IDENTITY_XYZW), r"hand2world position_m must have shape \(3,\), got \(2,\)"),
        ("here", r"hand2world must be a Pose or a \(position_m, quat_xyzw\) pair, got str"),
    ],
)
def test_bad_hand_pose_is_rejected_and_gives_no_force(hand, match) -> None:
    controller = _grasped()
    with pytest.raises(InputError, match=match):
        controller.update(0.01, hand, ORIGIN, ZERO_TWIST, False)
    # the rejected update left no trace: the same time is accepted next
    command = controller.update(0.01, ORIGIN, ORIGIN, ZERO_TWIST, False)
    np.testing.assert_allclose(command.force_world_n, np.zeros(3), rtol=0, atol=1e-12)


def test_nearly_unit_quaternion_is_normalised() -> None:
    quat = as_unit_quaternion([0.0, 0.0, 0.0, 1.004], "hand2world")
    np.testing.assert_allclose(quat, IDENTITY_XYZW)
    controller = _grasped()
    command = controller.update(0.01, (np.zeros(3), [0.0, 0.0, 0.0, 0.995]), ORIGIN, ZERO_TWIST, False)
    np.testing.assert_allclose(command.torque_world_nm, np.zeros(3), atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (dict(part2world=(np.zeros(3), [float("nan")] * 4)), InputError, r"part2world quaternion must be finite"),
        (dict(part_twist=np.zeros(5)), InputError, r"part_twist must have shape \(6,\).*got \(5,\)"),
        (dict(part_twist=[float("nan")] * 6), InputError, r"part_twist must be finite"),
        (dict(t_s=0.0), InputError, r"t_s must be finite and > the previous time 0.0, got 0.0"),
        (dict(t_s=float("nan")), InputError, r"t_s must be finite"),
        (dict(part_name="other"), StiffnessError, r"update\(\) for part 'other' but the grasped part is 'r'"),
        (dict(free_motion=FreeMotion(np.array([[1.0, 1.0, 0.0]]))), InputError, r"rows must be orthonormal"),
        (dict(free_motion=FreeMotion(np.zeros((4, 3)))), InputError, r"must have shape \(k, 3\) with 0 <= k <= 3, got \(4, 3\)"),
    ],
)
def test_bad_update_input_is_rejected(kwargs, error, match) -> None:
    controller = _grasped()
    arguments = dict(t_s=0.01, hand2world=ORIGIN, part2world=ORIGIN, part_twist=ZERO_TWIST, constrained=False)
    arguments.update(kwargs)
    with pytest.raises(error, match=match):
        controller.update(**arguments)


def test_update_without_a_grasp_and_unknown_part_are_errors() -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    with pytest.raises(StiffnessError, match=r"no part grasped; call grasp\(\) first"):
        controller.update(0.01, ORIGIN, ORIGIN, ZERO_TWIST, False)
    with pytest.raises(StiffnessError, match=r"unknown part 'ghost'"):
        controller.history("ghost")
    assert controller.release() is None


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(mass_kg=0.0), r"mass_kg must be finite and > 0, got 0.0"),
        (dict(mass_kg=float("nan")), r"mass_kg must be finite and > 0"),
        (dict(inertia_kg_m2=[1.0, 2.0]), r"inertia_kg_m2 must be a scalar, shape \(3,\) or \(3, 3\), got shape \(2,\)"),
        (dict(inertia_kg_m2=-1.0), r"inertia_kg_m2 must be positive definite"),
        (dict(inertia_kg_m2=[[1, 2, 0], [0, 1, 0], [0, 0, 1]]), r"inertia_kg_m2 tensor must be symmetric"),
        (dict(part_name=""), r"part_name must be a non-empty string"),
        (dict(max_force_n=-5.0), r"max_force_n must be finite and > 0"),
        (dict(part2world=(np.zeros(3), [0.0, 0.0, 2.0, 0.0])), r"part2world quaternion must have norm 1"),
    ],
)
def test_bad_grasp_input_is_rejected(kwargs, match) -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    arguments = dict(part_name="r", mass_kg=1.0, inertia_kg_m2=0.01, part2world=ORIGIN, hand2world=ORIGIN,
                     constrained=False, t_s=0.0)
    arguments.update(kwargs)
    with pytest.raises(InputError, match=match):
        controller.grasp(**arguments)
    assert controller.grasped_part is None


def test_inertia_forms_give_the_smallest_principal_moment() -> None:
    assert smallest_principal_inertia_kg_m2(0.5) == pytest.approx(0.5, rel=1e-12)
    assert smallest_principal_inertia_kg_m2([3.0, 1.0, 2.0]) == pytest.approx(1.0, rel=1e-12)
    tensor = Rotation.from_rotvec([0.3, 0.2, 0.1]).as_matrix() @ np.diag([3.0, 1.0, 2.0]) @ Rotation.from_rotvec(
        [0.3, 0.2, 0.1]).as_matrix().T
    assert smallest_principal_inertia_kg_m2(tensor) == pytest.approx(1.0)


def test_bad_history_and_config_are_rejected() -> None:
    controller = StiffnessController(ExperienceTable(), quiet_config())
    with pytest.raises(InputError, match=r"history h2_n_per_m of part 'r' must be finite and >= 0, got -1.0"):
        controller.set_history("r", PartHistory(h2_n_per_m=-1.0))
    with pytest.raises(InputError, match=r"band must satisfy 0 < band_low < 1 < band_high"):
        StiffnessConfig(band_low=0.9, band_high=0.95)
    with pytest.raises(InputError, match=r"window_s must be finite and > 0"):
        StiffnessConfig(window_s=0.0)
