"""The hand spring evaluated at every physics step: its wrench, its stability bound, and a delayed loop that stays stable."""

import math
from collections import deque

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.coupling import (
    EXTRAPOLATION_HORIZON_S, HandSpring, explicit_step_stable, retargeted, spring_target, spring_wrench, step_matrix,
)
from virdas_ros.core.geometry import Pose
from virdas_ros.core.errors import InputError
from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.stiffness import PartHistory, StiffnessConfig, StiffnessController, clamp_coupling

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
ZERO = np.zeros(3)


def spring(**overrides) -> HandSpring:
    values = dict(part_name="peg", stamp_s=1.0, target_position_m=[0.1, 0.0, 0.0], target_quat_xyzw=IDENTITY,
                  force_stiffness_n_per_m=100.0, torque_stiffness_nm_per_rad=2.0, force_damping_n_s_per_m=1.0,
                  torque_damping_nm_s_per_rad=0.1, hand_linear_velocity_m_s=ZERO, hand_angular_velocity_rad_s=ZERO,
                  carried_force_n=[0.0, 0.0, 0.18])
    values.update(overrides)
    return HandSpring.validated(**values)


def test_the_wrench_pulls_the_part_to_its_target_and_carries_the_weight():
    force, torque = spring_wrench(spring(), 0.0, np.zeros(3), IDENTITY, ZERO, ZERO)
    np.testing.assert_allclose(force, [10.0, 0.0, 0.18])
    np.testing.assert_allclose(torque, ZERO, atol=1e-12)
    # at the target, moving with the hand: only the carried weight
    force, _ = spring_wrench(spring(), 0.0, np.array([0.1, 0.0, 0.0]), IDENTITY, ZERO, ZERO)
    np.testing.assert_allclose(force, [0.0, 0.0, 0.18], atol=1e-12)
    # the damper acts on the velocity relative to the hand
    force, _ = spring_wrench(spring(), 0.0, np.array([0.1, 0.0, 0.0]), IDENTITY, np.array([0.0, 0.5, 0.0]), ZERO)
    np.testing.assert_allclose(force, [0.0, -0.5, 0.18], atol=1e-12)


def test_the_torsion_spring_turns_the_part_to_the_target_orientation():
    target = Rotation.from_rotvec([0.0, 0.0, 0.2]).as_quat()
    _, torque = spring_wrench(spring(target_quat_xyzw=target), 0.0, np.array([0.1, 0.0, 0.0]), IDENTITY, ZERO, ZERO)
    np.testing.assert_allclose(torque, [0.0, 0.0, 0.4], atol=1e-12)


def test_the_target_is_held_or_moved_on_with_the_hand_velocity():
    moving = spring(hand_linear_velocity_m_s=[0.2, 0.0, 0.0], hand_angular_velocity_rad_s=[0.0, 0.0, 1.0])
    held_m, held_rotation = spring_target(moving, 0.05, extrapolate=False)
    np.testing.assert_allclose(held_m, [0.1, 0.0, 0.0])
    assert held_rotation.magnitude() == pytest.approx(0.0)
    moved_m, moved_rotation = spring_target(moving, 0.05, extrapolate=True)
    np.testing.assert_allclose(moved_m, [0.11, 0.0, 0.0])
    np.testing.assert_allclose(moved_rotation.as_rotvec(), [0.0, 0.0, 0.05], atol=1e-12)


def test_an_old_spring_is_moved_on_for_the_extrapolation_horizon_only():
    moving = spring(hand_linear_velocity_m_s=[0.2, 0.0, 0.0], hand_angular_velocity_rad_s=[0.0, 0.0, 1.0])
    late_m, late_rotation = spring_target(moving, 0.6, extrapolate=True)
    np.testing.assert_allclose(late_m, [0.1 + 0.2 * EXTRAPOLATION_HORIZON_S, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(late_rotation.as_rotvec(), [0.0, 0.0, EXTRAPOLATION_HORIZON_S], atol=1e-12)


@pytest.mark.parametrize("override, words", [
    (dict(force_stiffness_n_per_m=math.nan), "force_stiffness_n_per_m"),
    (dict(force_damping_n_s_per_m=-1.0), "force_damping_n_s_per_m"),
    (dict(target_position_m=[0.0, math.inf, 0.0]), "target position"),
    (dict(target_quat_xyzw=[0.0, 0.0, 0.0, 2.0]), "norm"),
    (dict(hand_linear_velocity_m_s=[1.0, 2.0]), "shape"),
])
def test_a_bad_spring_is_one_clear_error(override, words):
    with pytest.raises(InputError, match=words):
        spring(**override)


def spectral_radius(stiffness, damping, mass, h):
    return float(np.max(np.abs(np.linalg.eigvals(step_matrix(stiffness, damping, mass, h)))))


def test_the_stability_bound_is_the_eigenvalue_region_of_the_step():
    mass, h = 0.018, 0.001
    for s in np.linspace(0.05, 4.5, 46):
        for d in np.linspace(0.0, 2.4, 25):
            stiffness, damping = s * mass / h**2, d * mass / h
            radius = spectral_radius(stiffness, damping, mass, h)
            if d == 0.0:
                assert explicit_step_stable(stiffness, damping, mass, h) == (radius <= 1.0 + 1e-9 and s < 4.0)
            elif abs(s + 2 * d - 4.0) > 1e-6 and abs(d - 2.0) > 1e-6:
                assert explicit_step_stable(stiffness, damping, mass, h) == (radius < 1.0), (s, d, radius)
    # the undamped bound C h^2 / m < 4
    assert explicit_step_stable(3.99 * mass / h**2, 0.0, mass, h)
    assert not explicit_step_stable(4.01 * mass / h**2, 0.0, mass, h)


@pytest.mark.parametrize("mass", [0.001, 0.018, 1.0, 100.0])
@pytest.mark.parametrize("h", [0.0005, 0.001, 0.004])
def test_the_clamp_at_the_physics_step_is_stable_for_any_requested_stiffness(mass, h):
    for requested in (1.0, 1e3, 1e6, 1e12):
        gains = clamp_coupling(requested, 0.7, mass, h)
        assert explicit_step_stable(gains.stiffness, gains.damping, mass, h)
        assert spectral_radius(gains.stiffness, gains.damping, mass, h) < 1.0


def physics_loop(delay_s: float, extrapolate: bool, mass_kg: float = 0.018, update_hz: float = 100.0,
                 duration_s: float = 3.0, stiffness_n_per_m: float = 1e6):
    """A point mass stepped at 1 kHz under the controller's spring, evaluated at every step; the
    controller (100 Hz hand poses, tuning on) sees the part state ``delay_s`` late and its spring
    reaches the physics ``delay_s`` after the hand pose it was computed for.

    Returns (largest error [m], RMS error after the start [m], final error [m], clamp active share)."""
    h = 0.001
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=h, spring_in_physics=True))
    controller.set_history("part", PartHistory(h1_n_per_m=stiffness_n_per_m))
    controller.grasp("part", mass_kg, mass_kg * 1e-5, (np.zeros(3), IDENTITY), (np.zeros(3), IDENTITY), False, 0.0)
    position, velocity = np.zeros(3), np.zeros(3)
    past = deque([(0.0, position.copy(), velocity.copy())])
    in_flight: deque[tuple[float, HandSpring]] = deque()
    held: HandSpring | None = None
    errors, clamped, updates = [], 0, 0
    reach = np.array([0.2, 0.1, 0.05])
    steps_per_update = int(round(1.0 / (update_hz * h)))

    def hand_at(t):
        u = min(max((t - 0.2) / 1.0, 0.0), 1.0)  # minimum jerk 0.2 s to 1.2 s, then held
        return reach * (10 * u**3 - 15 * u**4 + 6 * u**5)

    for step in range(int(duration_s / h)):
        t = step * h
        past.append((t, position.copy(), velocity.copy()))
        if step % steps_per_update == 0 and step > 0:
            while len(past) > 1 and past[1][0] <= t - delay_s:
                past.popleft()
            _, seen_position, seen_velocity = past[0]
            command = controller.update(t, (hand_at(t), IDENTITY), (seen_position, IDENTITY),
                                        np.concatenate([seen_velocity, ZERO]), False)
            state = command.state
            updates += 1
            clamped += state.force.clamp_active
            in_flight.append((t + delay_s, HandSpring.validated(
                "part", t, command.target_position_m, command.target_quat_xyzw, state.force.stiffness_used,
                state.torque.stiffness_used, state.force.damping,
                state.torque.damping, command.hand_velocity_m_s, command.hand_angular_velocity_rad_s, ZERO)))
        while in_flight and in_flight[0][0] <= t + 1e-12:
            held = in_flight.popleft()[1]
        force = np.zeros(3)
        if held is not None:
            force, _ = spring_wrench(held, t - held.stamp_s, position, IDENTITY, velocity, ZERO, extrapolate)
        velocity = velocity + h * force / mass_kg
        position = position + h * velocity
        if not np.all(np.isfinite(position)) or np.linalg.norm(position) > 10.0:
            return math.inf, math.inf, math.inf, clamped / max(updates, 1)
        errors.append(float(np.linalg.norm(position - hand_at(t - delay_s if not extrapolate else t))))
    errors_m = np.array(errors)
    return (float(errors_m.max()), float(np.sqrt(np.mean(errors_m[int(0.2 / h):] ** 2))), float(errors_m[-1]),
            clamped / max(updates, 1))


@pytest.mark.parametrize("delay_s", [0.0, 0.05, 0.1])
def test_a_spring_evaluated_in_the_physics_stays_stable_under_transport_delay(delay_s):
    worst_m, _, final_m, clamp_share = physics_loop(delay_s, extrapolate=True)
    # stable and at its target: the delay only shifts the target in time
    assert worst_m < 0.02, worst_m
    assert final_m < 1e-4, final_m
    # the requested stiff spring is clamped to the step bound, not to near nothing
    assert clamp_share == 1.0


def test_a_plain_wrench_clamp_would_soften_the_same_spring_for_the_delay():
    """The reason the spring travels to the physics: the delay clamp for a 100 ms loop allows
    ``0.25 m / tau^2`` (about 0.4 N/m for the peg), the step clamp ``m / h^2`` (18 000 N/m)."""
    in_physics = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.001, spring_in_physics=True,
                                                                        loop_delay_s=0.1))
    plain = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.001, loop_delay_s=0.1))
    limits = [c._stiffness_limit(0.018, 0.001) for c in (in_physics, plain)]
    assert limits[0] == pytest.approx(0.018 / 0.001**2)
    assert limits[1] < 1.0


def test_extrapolating_the_target_follows_the_hand_closer_than_holding_it():
    _, rms_extrapolated_m, _, _ = physics_loop(0.0, extrapolate=True)
    _, rms_held_m, _, _ = physics_loop(0.0, extrapolate=False)
    assert rms_extrapolated_m < rms_held_m, (rms_extrapolated_m, rms_held_m)


def as_hand_spring(command, stamp_s: float, carried_n=(0.0, 0.0, 0.18)) -> HandSpring:
    return HandSpring.validated("peg", stamp_s, command.target_position_m, command.target_quat_xyzw,
                                command.force_stiffness_n_per_m, command.torque_stiffness_nm_per_rad,
                                command.force_damping_n_s_per_m, command.torque_damping_nm_s_per_rad,
                                command.hand_velocity_m_s, command.hand_angular_velocity_rad_s, carried_n)


def test_a_spring_moved_on_to_a_newer_hand_pose_is_the_controllers_spring_for_that_pose():
    """The physics moves the held spring on with each hand pose: what it holds must be the spring the controller
    would send for that pose (target, orientation, hand velocities), with the gains it sent."""
    config = StiffnessConfig(timestep_s=0.001, spring_in_physics=True, clamp_enabled=False)
    controller = StiffnessController(ExperienceTable(), config)
    controller.set_history("peg", PartHistory(h1_n_per_m=100.0, hs1_nm_per_rad=2.0, h2_n_per_m=300.0, hs2_nm_per_rad=5.0))
    rng = np.random.default_rng(7)

    def hand_at(k: int) -> Pose:
        return Pose(np.array([0.3 + 0.02 * math.sin(0.2 * k), 0.01 * math.cos(0.3 * k), 0.05]),
                    Rotation.from_rotvec([0.1 * math.sin(0.1 * k), 0.05, 0.3 * math.cos(0.2 * k)]).as_quat())

    part_at_grasp = Pose(np.array([0.0, 0.0, 0.02]), Rotation.from_rotvec([0.0, 0.2, 0.0]).as_quat())
    controller.grasp("peg", 1.0, 0.01, part_at_grasp, hand_at(0), False, 0.0)
    for k in range(1, 40):
        sent: list = []
        part = Pose(rng.normal(0.0, 0.003, 3), Rotation.from_rotvec(rng.normal(0.0, 0.02, 3)).as_quat())
        controller.update(0.01 * k, hand_at(k), part, ZERO_TWIST, False, on_spring=sent.append)
        expected = controller.spring_for(0.01 * (k + 1), hand_at(k + 1))  # the controller's next, from this one's pose
        now = hand_at(k + 1)
        moved = retargeted(as_hand_spring(sent[-1], 0.01 * k), (10_000_000 * k, hand_at(k).position_m, hand_at(k).quat_xyzw),
                           (10_000_000 * (k + 1), now.position_m, now.quat_xyzw))
        assert moved.stamp_s == pytest.approx(0.01 * (k + 1), abs=1e-15)
        np.testing.assert_allclose(moved.target_position_m, expected.target_position_m, rtol=0, atol=1e-15)
        assert abs(np.dot(moved.target_quat_xyzw, expected.target_quat_xyzw)) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(moved.hand_linear_velocity_m_s, expected.hand_velocity_m_s, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(moved.hand_angular_velocity_rad_s, expected.hand_angular_velocity_rad_s,
                                   rtol=1e-9, atol=1e-12)
        # the gains and the carried force are the spring's own
        assert (moved.force_stiffness_n_per_m, moved.torque_stiffness_nm_per_rad, moved.force_damping_n_s_per_m,
                moved.torque_damping_nm_s_per_rad) == (sent[-1].force_stiffness_n_per_m, sent[-1].torque_stiffness_nm_per_rad,
                                                       sent[-1].force_damping_n_s_per_m, sent[-1].torque_damping_nm_s_per_rad)
        np.testing.assert_array_equal(moved.carried_force_n, [0.0, 0.0, 0.18])


ZERO_TWIST = np.zeros(6)


def test_a_spring_is_moved_on_only_to_a_later_hand_pose():
    held = spring()
    pose = (1_000_000_000, np.zeros(3), IDENTITY)
    for stamp_ns in (1_000_000_000, 990_000_000):
        with pytest.raises(InputError, match="later stamp"):
            retargeted(held, pose, (stamp_ns, np.ones(3), IDENTITY))
