"""The follower's compiled integration against the scipy ``Rotation`` loop it replaces."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.stiffness import CouplingGains, PartHistory, StiffnessConfig, StiffnessController
from virdas_ros.core.stiffness import follower_kernel
from virdas_ros.core.stiffness.follower import _Follower
from virdas_ros.core.stiffness.follower_kernel import _as_rotvec, _compose, _from_rotvec, finite_and_near, follow_spring

TIGHT = dict(rtol=1e-12, atol=1e-12)


def rotation_loop(position, velocity, rotation, angular_velocity, target_m, target_rot, hand_v, hand_w, gains_f,
                  gains_t, mass_kg, inertia_kg_m2, h, steps):
    """The follower's interval as it was integrated with scipy rotations, step by step (the oracle)."""
    position, velocity, angular_velocity = position.copy(), velocity.copy(), angular_velocity.copy()
    turn = Rotation.from_rotvec(h * hand_w)
    for k in range(steps):
        elapsed = k * h
        force = gains_f.stiffness * (target_m + elapsed * hand_v - position) + gains_f.damping * (hand_v - velocity)
        torque = (gains_t.stiffness * (target_rot * rotation.inv()).as_rotvec()
                  + gains_t.damping * (hand_w - angular_velocity))
        velocity = velocity + h * force / mass_kg
        position = position + h * velocity
        angular_velocity = angular_velocity + h * torque / inertia_kg_m2
        rotation = Rotation.from_rotvec(h * angular_velocity) * rotation
        target_rot = turn * target_rot
    return position, velocity, rotation, angular_velocity


def gains(stiffness, damping):
    return CouplingGains(stiffness, damping, False, False)


def random_case(rng, relative_angle_rad=None, spin=True):
    """A body near its target, a stable coupling (omega h below 1), and the hand moving (or not turning)."""
    mass_kg, inertia_kg_m2, h = rng.uniform(0.01, 2.0), rng.uniform(1e-6, 1e-3), 1e-3
    force = gains(mass_kg * rng.uniform(10.0, 900.0) ** 2, mass_kg * rng.uniform(0.0, 50.0))
    torque = gains(inertia_kg_m2 * rng.uniform(10.0, 900.0) ** 2, inertia_kg_m2 * rng.uniform(0.0, 50.0))
    rotation = Rotation.random(random_state=rng)
    if relative_angle_rad is None:
        target = Rotation.random(random_state=rng)
    else:
        axis = rng.normal(size=3)
        target = Rotation.from_rotvec(relative_angle_rad * axis / np.linalg.norm(axis)) * rotation
    hand_w = rng.normal(scale=3.0, size=3) if spin else np.zeros(3)
    angular_velocity = rng.normal(scale=3.0, size=3) if spin else np.zeros(3)
    return dict(position=rng.normal(scale=0.1, size=3), velocity=rng.normal(scale=0.5, size=3), rotation=rotation,
                angular_velocity=angular_velocity, target_m=rng.normal(scale=0.1, size=3), target_rot=target,
                hand_v=rng.normal(scale=0.5, size=3), hand_w=hand_w, gains_f=force, gains_t=torque, mass_kg=mass_kg,
                inertia_kg_m2=inertia_kg_m2, h=h)


def compiled(case, steps):
    return follow_spring(case["position"], case["velocity"], case["rotation"].as_quat(), case["angular_velocity"],
                         case["target_m"], case["target_rot"].as_quat(), case["hand_v"], case["hand_w"],
                         case["gains_f"].stiffness, case["gains_f"].damping, case["gains_t"].stiffness,
                         case["gains_t"].damping, case["mass_kg"], case["inertia_kg_m2"], case["h"], steps)


def assert_same(case, steps):
    position, velocity, rotation, angular_velocity = rotation_loop(**case, steps=steps)
    got_position, got_velocity, got_quat, got_angular_velocity = compiled(case, steps)
    np.testing.assert_allclose(got_position, position, **TIGHT)
    np.testing.assert_allclose(got_velocity, velocity, **TIGHT)
    np.testing.assert_allclose(got_quat, rotation.as_quat(), **TIGHT)  # the same path: no sign to choose
    np.testing.assert_allclose(got_angular_velocity, angular_velocity, **TIGHT)


def test_the_quaternion_formulas_are_scipys():
    """Products, exponentials and rotation vectors as ``Rotation`` computes them, to the bit here: at a
    half turn (w = 0) the sign scipy picks decides which way a spring torque turns."""
    rng = np.random.default_rng(0)
    rotations = list(Rotation.random(200, random_state=rng)) + [Rotation.from_quat(q) for q in (
        [0.6, 0.8, 0, 0], [-0.6, 0.8, 0, 0], [0, -0.6, 0.8, 0], [0, 0.6, -0.8, 0], [0, 0, -1, 0], [-1, 0, 0, 0],
        [-0.0, -0.6, 0.8, 0], [-0.6, 0.8, 0, -0.0], [1e-9, 0, 0, -1], [-1e-4, 2e-4, 0, 1])]
    quats = [rotation.as_quat() for rotation in rotations]
    for q, rotation in zip(quats, rotations):
        rotvec = np.empty(3)
        _as_rotvec(q, rotvec)
        expected = rotation.as_rotvec()
        np.testing.assert_array_equal(rotvec, expected)
        np.testing.assert_array_equal(np.signbit(rotvec), np.signbit(expected))
    for scale in (0.0, 1e-9, 5e-4, 1e-3, 2e-3, 1.0, 3.0):
        for vector in rng.normal(size=(20, 3)):
            quat = np.empty(4)
            _from_rotvec(*(scale * vector), quat)
            np.testing.assert_array_equal(quat, Rotation.from_rotvec(scale * vector).as_quat())
    for k in range(100):
        product = np.empty(4)
        _compose(quats[k], quats[100 + k], product)
        np.testing.assert_array_equal(product, (rotations[k] * rotations[100 + k]).as_quat())


@pytest.mark.parametrize("steps", [1, 10, 1000])
def test_the_kernel_integrates_as_the_rotation_loop(steps):
    rng = np.random.default_rng(steps)
    for _ in range(20):
        assert_same(random_case(rng), steps)


@pytest.mark.parametrize("steps", [1, 10, 100])
def test_the_kernel_agrees_near_a_half_turn_and_without_spin(steps):
    """The relative rotation just short of and just past pi (where the shorter rotation flips sign),
    tiny ones (the series branches) and none; with the hand and the body not turning at all."""
    rng = np.random.default_rng(100 + steps)
    for angle in (math.pi - 1e-6, math.pi - 1e-3, math.pi, math.pi + 1e-3, 2e-3, 5e-4, 1e-9, 0.0):
        for spin in (True, False):
            assert_same(random_case(rng, relative_angle_rad=angle, spin=spin), steps)


def test_the_kernel_leaves_its_inputs_alone():
    case = random_case(np.random.default_rng(7))
    arrays = [case["position"], case["velocity"], case["angular_velocity"], case["target_m"], case["hand_v"],
              case["hand_w"]]
    before = [array.copy() for array in arrays]
    quat, target_quat = case["rotation"].as_quat(), case["target_rot"].as_quat()
    quats_before = [quat.copy(), target_quat.copy()]
    follow_spring(case["position"], case["velocity"], quat, case["angular_velocity"], case["target_m"], target_quat,
                  case["hand_v"], case["hand_w"], 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1e-3, 10)
    for array, copy in zip(arrays + [quat, target_quat], before + quats_before):
        np.testing.assert_array_equal(array, copy)


def test_step_in_physics_follows_the_rotation_loop_update_after_update():
    """Several updates of ``_Follower.step_in_physics`` (each holding the previous update's spring),
    against the oracle run on the same springs."""
    rng = np.random.default_rng(3)
    follower = _Follower()
    mass_kg, inertia_kg_m2, timestep_s = 0.3, 2e-4, 1e-3
    expected = None
    spring = None
    time_s = 0.0
    for _ in range(12):
        dt_s = float(rng.choice([0.01, 0.0104, 0.0005]))  # 10 steps, 10 steps of 1.04 ms, 1 step
        time_s += dt_s
        case = random_case(rng)
        force, torque = gains(300.0, 5.0), gains(0.05, 0.002)
        followed = follower.step_in_physics(time_s, dt_s, mass_kg, inertia_kg_m2, timestep_s, case["target_m"],
                                            case["target_rot"], case["hand_v"], case["hand_w"], force, torque)
        if expected is None:  # the first update starts following the hand
            expected = (case["target_m"], case["hand_v"], case["target_rot"], case["hand_w"])
        else:
            steps = max(1, min(1000, int(round(dt_s / timestep_s))))
            expected = rotation_loop(*expected, *spring, mass_kg, inertia_kg_m2, dt_s / steps, steps)
        spring = (case["target_m"], case["target_rot"], case["hand_v"], case["hand_w"], force, torque)
        assert followed.t_s == time_s and len(follower.states) == 1
        np.testing.assert_allclose(followed.position_m, expected[0], **TIGHT)
        np.testing.assert_allclose(followed.velocity_m_per_s, expected[1], **TIGHT)
        np.testing.assert_allclose(followed.rotation.as_quat(), expected[2].as_quat(), **TIGHT)
        np.testing.assert_allclose(followed.angular_velocity_rad_per_s, expected[3], **TIGHT)
        assert follower.spring[1] is case["target_rot"]


def test_a_diverging_follower_starts_again_following_the_hand():
    follower = _Follower()
    target, still = np.zeros(3), np.zeros(3)
    follower.step_in_physics(0.0, 0.01, 1.0, 1e-4, 1e-3, target, Rotation.identity(), still, still,
                             gains(1e9, 0.0), gains(1.0, 0.0))
    far = np.array([1.0, 0.0, 0.0])
    follower.step_in_physics(0.01, 0.01, 1.0, 1e-4, 1e-3, far, Rotation.identity(), still, still,
                             gains(1e9, 0.0), gains(1.0, 0.0))
    # 1e9 N/m on 1 kg at 1 ms steps is far past the explicit bound: it runs away and restarts at the target
    followed = follower.step_in_physics(0.02, 0.01, 1.0, 1e-4, 1e-3, far, Rotation.identity(), still, still,
                                        gains(1e9, 0.0), gains(1.0, 0.0))
    np.testing.assert_array_equal(followed.position_m, far)
    assert followed.t_s == 0.02 and len(follower.states) == 1


def test_the_warm_up_compiles_the_signature_a_real_update_uses():
    """The controller warms the kernel up when made; its updates must find it compiled (another argument
    type would compile a second specialization inside a hand pose's callback)."""
    follower_kernel.warm_up()
    before = [list(kernel.signatures) for kernel in follower_kernel.KERNELS]
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.001, spring_in_physics=True))
    controller.set_history("part", PartHistory(h1_n_per_m=500.0))
    controller.grasp("part", 0.05, [1e-5, 2e-5, 3e-5], (np.zeros(3), identity), (np.zeros(3), identity), False, 0.0)
    for k in range(1, 6):
        t = 0.01 * k
        hand = (np.array([0.01 * t, 0.0, 0.0]), Rotation.from_rotvec([0.0, 0.0, t]).as_quat())
        controller.update(t, hand, (np.zeros(3), identity), np.zeros(6), False)
    assert controller._grasp is not None and len(controller._grasp.follower.states) == 1
    assert [list(kernel.signatures) for kernel in follower_kernel.KERNELS] == before
    assert all(len(signatures) == 1 for signatures in before), before


def test_the_finite_and_near_test_is_the_numpy_one():
    rng = np.random.default_rng(11)
    target = rng.normal(size=3)
    cases = [rng.normal(scale=scale, size=(3, 3)) for scale in (1.0, 300.0, 1e3, 1e200, 1e308)]
    for special in (math.nan, math.inf, -math.inf):
        for row in range(3):
            values = rng.normal(size=(3, 3))
            values[row, 1] = special
            cases.append(values)
    cases.append(np.array([target + [1e3, 0.0, 0.0], np.zeros(3), np.zeros(3)]))  # at the bound: kept
    cases.append(np.array([target + [1e3 + 1e-9, 0.0, 0.0], np.zeros(3), np.zeros(3)]))
    for position, velocity, angular_velocity in cases:
        with np.errstate(over="ignore", invalid="ignore"):
            finite = math.isfinite(float(position.sum() + velocity.sum() + angular_velocity.sum()))
            expected = finite and not float(np.linalg.norm(position - target)) > 1e3
        assert finite_and_near(position, velocity, angular_velocity, target, 1e3) == expected


def test_the_rotation_displacements_are_scipys_to_the_bit():
    rng = np.random.default_rng(11)
    now = rng.normal(size=(300, 4))
    then = rng.normal(size=(300, 4))
    then[::3] = now[::3] * np.where(rng.random((100, 1)) < 0.5, -1.0, 1.0) + 1e-9 * rng.normal(size=(100, 4))  # tiny turns
    now[:3], then[:3] = [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0]], [[0.0, 0.0, 0.0, 1.0]] * 3
    expected = (Rotation.from_quat(now) * Rotation.from_quat(then).inv()).as_rotvec()  # from_quat normalises too
    assert np.array_equal(follower_kernel.rotation_displacements(now, then), expected)
    from virdas_ros.core.stiffness.law import rotation_displacement_rotvec

    unit_now, unit_then = now[5] / np.linalg.norm(now[5]), then[5] / np.linalg.norm(then[5])
    assert np.array_equal(rotation_displacement_rotvec(unit_now, unit_then),
                          (Rotation.from_quat(unit_now) * Rotation.from_quat(unit_then).inv()).as_rotvec())


def test_the_spring_target_rotation_is_scipys_to_the_bit():
    rng = np.random.default_rng(5)
    for k in range(200):
        quats = rng.normal(size=(4, 4))
        if k % 4 == 0:
            quats[3] = quats[0] * (1.0 if k % 8 else -1.0)  # the part at the hand's orientation: a zero turn
        hand, hand_at_grasp, part_at_grasp, part = quats
        target = Rotation.from_quat(hand) * Rotation.from_quat(hand_at_grasp).inv() * Rotation.from_quat(part_at_grasp)
        target_xyzw, twist = follower_kernel.spring_target_rotation(hand, hand_at_grasp, part_at_grasp, part)
        assert np.array_equal(target_xyzw, target.as_quat())
        assert np.array_equal(twist, (target * Rotation.from_quat(part).inv()).as_rotvec())


def test_the_compiled_spring_wrench_is_the_coupling_law_bit_for_bit():
    """The physics' per-step spring (``coupling.spring_wrench_compiled``, ``follower_kernel.spring_wrench``) gives
    what ``core/coupling.spring_wrench`` gives with scipy, to the bit, held and extrapolated, on random springs and
    states (half turns included)."""
    from virdas_ros.core.coupling import HandSpring, spring_wrench, spring_wrench_compiled

    rng = np.random.default_rng(21)
    for case in range(3000):
        quats = rng.normal(size=(2, 4))
        if case % 50 == 0:  # the part half a turn from the target
            quats[1] = (Rotation.from_quat(quats[0]) * Rotation.from_rotvec([0.0, 0.0, math.pi])).as_quat()
        spring = HandSpring.validated("p", 0.0, rng.normal(size=3), quats[0] / np.linalg.norm(quats[0]),
                                      *rng.uniform(0.0, 500.0, size=4), rng.normal(size=3), rng.normal(size=3),
                                      rng.normal(size=3))
        com, velocity, angular = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        elapsed_s = float(rng.choice([0.0, -0.01, rng.uniform(0.0, 0.2)]))
        for extrapolate in (True, False):
            expected = spring_wrench(spring, elapsed_s, com, quats[1], velocity, angular, extrapolate)
            got = spring_wrench_compiled(spring, elapsed_s, com, quats[1], velocity, angular, extrapolate)
            np.testing.assert_array_equal(got[0], expected[0])
            np.testing.assert_array_equal(got[1], expected[1])
