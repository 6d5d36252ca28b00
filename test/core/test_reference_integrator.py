"""The reference integrator against analytic results: pendulum periods, energy, momentum, springs, joint drift."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline
from scipy.spatial.transform import Rotation
from scipy.special import ellipk

from virdas_ros.core.errors import InputError
from virdas_ros.core.reference_integrator import (
    JointConstraint, ReferenceIntegrator, RigidBody, RigidState, form_joint, rotations_from_quaternions, simulate,
)

G = 9.81
LENGTH_M = 0.5
MASS_KG = 1.0
BOB_RADIUS_M = 0.02
# anchor z along the scene y axis (the pendulum swings in the x-z plane)
HINGE2WORLD = np.eye(4)
HINGE2WORLD[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def sphere_inertia(mass_kg: float, radius_m: float) -> np.ndarray:
    return 0.4 * mass_kg * radius_m ** 2 * np.eye(3)


def pendulum(theta0_rad: float, **options) -> tuple[ReferenceIntegrator, RigidState, float]:
    """A sphere on a massless rod, hinged at the origin about y; returns the moment of inertia about the pivot too."""
    inertia = sphere_inertia(MASS_KG, BOB_RADIUS_M)
    state = RigidState.make([[LENGTH_M * np.sin(theta0_rad), 0.0, -LENGTH_M * np.cos(theta0_rad)]])
    joint = form_joint("revolute", None, 0, HINGE2WORLD, state, name="hinge")
    integrator = ReferenceIntegrator([RigidBody("bob", MASS_KG, inertia)], [joint], gravity_m_s2=[0, 0, -G], **options)
    return integrator, state, inertia[1, 1] + MASS_KG * LENGTH_M ** 2


def exact_period_s(pivot_inertia: float, theta0_rad: float) -> float:
    return 4.0 * np.sqrt(pivot_inertia / (MASS_KG * G * LENGTH_M)) * ellipk(np.sin(theta0_rad / 2.0) ** 2)


def crossings(times, values, rates, upward: bool) -> list[float]:
    """Times where ``values`` crosses 0 (cubic Hermite between samples, with their rates)."""
    found = []
    for k in range(len(times) - 1):
        before, after = values[k], values[k + 1]
        if (before < 0 <= after) if upward else (before > 0 >= after):
            spline = CubicHermiteSpline(times[k:k + 2], values[k:k + 2], rates[k:k + 2])
            found.extend(r for r in spline.roots() if times[k] - 1e-12 <= r <= times[k + 1] + 1e-12)
    return found


def measured_period_s(integrator, state, timestep_s: float, duration_s: float) -> float:
    """Twice the time from the bob's downward to its upward crossing of x = 0 (released at rest at x > 0)."""
    times, xs, vxs = [], [], []
    simulate(integrator, state, timestep_s, int(duration_s / timestep_s),
             record=lambda t, s: (times.append(t), xs.append(s.positions_m[0, 0]), vxs.append(s.linear_m_s[0, 0])))
    down = crossings(times, xs, vxs, upward=False)
    up = crossings(times, xs, vxs, upward=True)
    return 2.0 * (up[0] - down[0])


def test_small_angle_period_matches_the_linear_and_the_exact_formula():
    theta0 = 0.01
    integrator, state, pivot_inertia = pendulum(theta0)
    linear_period = 2.0 * np.pi * np.sqrt(pivot_inertia / (MASS_KG * G * LENGTH_M))
    period = measured_period_s(integrator, state, 1e-3, 0.8 * linear_period)
    assert period == pytest.approx(exact_period_s(pivot_inertia, theta0), rel=1e-7)
    # the linear formula is off by theta0^2 / 16 only
    assert period == pytest.approx(linear_period, rel=1e-5)


def test_large_amplitude_period_error_below_1e_6_at_1_ms():
    theta0 = 2.0
    integrator, state, pivot_inertia = pendulum(theta0)
    expected = exact_period_s(pivot_inertia, theta0)
    period = measured_period_s(integrator, state, 1e-3, 0.8 * expected)
    assert abs(period - expected) / expected < 1e-6


def test_energy_and_joint_drift_of_a_swinging_double_pendulum_in_3d():
    bodies = [RigidBody("upper", 1.0, np.diag([0.02, 0.021, 0.002])), RigidBody("lower", 0.3, np.diag([0.004, 0.003, 0.0005]))]
    state = RigidState.make([[0.1, 0.0, -0.15], [0.2, 0.05, -0.4]],
                            Rotation.from_rotvec([[0.1, 0.2, 0.0], [0.0, 0.3, 0.1]]).as_quat(),
                            angular_rad_s=[[0.0, 0.0, 3.0], [1.0, 0.0, 0.0]])
    ball = np.eye(4)
    elbow = np.eye(4)
    elbow[:3, 3] = [0.15, 0.02, -0.3]
    joints = [form_joint("spherical", None, 0, ball, state, name="shoulder"),
              form_joint("spherical", 0, 1, elbow, state, name="elbow")]
    integrator = ReferenceIntegrator(bodies, joints, gravity_m_s2=[0, 0, -G])
    state = RigidState(*[a.copy() for a in (state.positions_m, state.quaternions_xyzw, state.linear_m_s, state.angular_rad_s)])
    integrator.project(state, 1e-3)  # the initial velocities onto the joints
    energy0 = integrator.energy(state)
    worst_m = 0.0
    for _ in range(1500):
        state = integrator.step(state, 1e-3)
        worst_m = max(worst_m, integrator.errors(state).error_m)
    assert abs(integrator.energy(state) - energy0) < 1e-6 * abs(energy0) + 1e-9
    assert worst_m < 1e-10
    assert np.allclose(np.linalg.norm(state.quaternions_xyzw, axis=1), 1.0, atol=1e-14)


def test_torque_free_body_spinning_about_its_intermediate_axis_flips_and_keeps_its_momentum():
    inertia = np.diag([1.0, 2.0, 3.0]) * 1e-3
    body = RigidBody("racket", 0.5, inertia)
    state = RigidState.make([[0.0, 0.0, 0.0]], angular_rad_s=[[0.01, 10.0, 0.01]])
    integrator = ReferenceIntegrator([body], gravity_m_s2=[0, 0, 0])
    momentum0 = integrator.momentum(state)[1]
    energy0 = integrator.energy(state)
    body_axis_y = []
    for _ in range(3000):
        state = integrator.step(state, 1e-3)
        body_axis_y.append(rotations_from_quaternions(state.quaternions_xyzw)[0][:, 1] @ momentum0)
    momentum = integrator.momentum(state)[1]
    assert np.linalg.norm(momentum) == pytest.approx(np.linalg.norm(momentum0), rel=1e-9)
    direction_change = np.arccos(np.clip(momentum @ momentum0 / (np.linalg.norm(momentum) * np.linalg.norm(momentum0)), -1, 1))
    assert direction_change < 1e-9
    assert integrator.energy(state) == pytest.approx(energy0, rel=1e-9)
    assert min(body_axis_y) < -0.9 * max(body_axis_y), "the intermediate axis did not flip"


def test_full_inertia_tensor_in_a_rotated_body_frame_gives_the_same_motion():
    principal = np.diag([1.0, 2.0, 3.0]) * 1e-3
    body2principal = Rotation.from_rotvec([0.3, -0.5, 0.7]).as_matrix()
    full = body2principal.T @ principal @ body2principal
    angular = np.array([[2.0, 5.0, -1.0]])
    principal_run = ReferenceIntegrator([RigidBody("p", 1.0, principal)], gravity_m_s2=[0, 0, 0])
    full_run = ReferenceIntegrator([RigidBody("f", 1.0, full)], gravity_m_s2=[0, 0, 0])
    quaternion_full = Rotation.from_matrix(body2principal).as_quat()  # so that the scene-frame inertias agree
    a = RigidState.make([[0, 0, 0]], angular_rad_s=angular)
    b = RigidState.make([[0, 0, 0]], [quaternion_full], angular_rad_s=angular)
    for _ in range(300):
        a, b = principal_run.step(a, 1e-3), full_run.step(b, 1e-3)
    assert np.allclose(a.angular_rad_s, b.angular_rad_s, atol=1e-12)
    assert np.allclose(a.rotations[0], b.rotations[0] @ body2principal.T, atol=1e-12)


def test_ball_joint_accelerations_satisfy_the_paper_equation():
    bodies = [RigidBody("i", 1.0, np.diag([0.01, 0.02, 0.015])), RigidBody("j", 2.0, np.diag([0.03, 0.01, 0.02]))]
    state = RigidState.make([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0]], Rotation.from_rotvec([[0.2, 0.1, 0.3], [0.5, 0, 0]]).as_quat())
    center = np.eye(4)
    center[:3, 3] = [0.1, 0.05, 0.02]
    joint = form_joint("spherical", 1, 0, center, state)
    integrator = ReferenceIntegrator(bodies, [joint], gravity_m_s2=[0, 0, -G], stabilization="none")
    # velocities consistent with the joint: w arbitrary, v_i from the contact point velocity
    w_i, w_j = np.array([1.0, -2.0, 3.0]), np.array([-0.5, 4.0, 1.0])
    c_i, c_j = center[:3, 3] - state.positions_m[0], center[:3, 3] - state.positions_m[1]
    v_j = np.array([0.2, 0.0, -0.1])
    v_i = v_j + np.cross(w_j, c_j) - np.cross(w_i, c_i)
    state = RigidState.make(state.positions_m, state.quaternions_xyzw, [v_i, v_j], [w_i, w_j])
    forces = np.array([[1.0, 2.0, 0.5], [-3.0, 0.0, 1.0]])
    torques = np.array([[0.1, 0.0, -0.2], [0.0, 0.3, 0.0]])
    linear_acc, angular_acc, _ = integrator.accelerations(state, forces, torques)
    left = linear_acc[0] + np.cross(angular_acc[0], c_i) + np.cross(w_i, np.cross(w_i, c_i))
    right = linear_acc[1] + np.cross(angular_acc[1], c_j) + np.cross(w_j, np.cross(w_j, c_j))
    assert np.allclose(left, right, atol=1e-10)


def test_slider_with_a_spring_follows_the_analytic_oscillation():
    mass, stiffness, amplitude = 0.2, 50.0, 0.01
    axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    anchor = np.eye(4)
    anchor[:3, :3] = np.column_stack([np.cross([0, 0, 1.0], axis), [0, 0, 1.0], axis])
    state = RigidState.make([amplitude * axis])
    anchor[:3, 3] = state.positions_m[0]
    joint = form_joint("prismatic", None, 0, anchor, state)
    integrator = ReferenceIntegrator([RigidBody("slider", mass, sphere_inertia(mass, 0.01))], [joint], gravity_m_s2=[0, 0, -G])

    def spring(_t, s):
        return -stiffness * s.positions_m, np.zeros((1, 3))

    omega = np.sqrt(stiffness / mass)
    worst = 0.0
    time_s = 0.0
    for _ in range(1000):
        state = integrator.step(state, 1e-3, time_s=time_s, force_law=spring)
        time_s += 1e-3
        worst = max(worst, abs(state.positions_m[0] @ axis - amplitude * np.cos(omega * time_s)))
    assert worst < 1e-9
    assert np.linalg.norm(np.cross(state.positions_m[0], axis)) < 1e-10  # gravity held by the joint


def test_a_prismatic_range_stops_the_slider_at_its_bound():
    state = RigidState.make([[0.0, 0.0, 0.0]])
    joint = JointConstraint("prismatic", None, 0, np.eye(4), np.eye(4), translation_range_m=(-0.01, 0.02))
    integrator = ReferenceIntegrator([RigidBody("s", 0.1, sphere_inertia(0.1, 0.01))], [joint], gravity_m_s2=[0, 0, 0])
    for _ in range(500):
        state = integrator.step(state, 1e-3, forces_n=[[0.0, 0.0, 1.0]])
    assert state.positions_m[0, 2] == pytest.approx(0.02, abs=1e-9)
    assert abs(state.linear_m_s[0, 2]) < 1e-9


def test_bad_input_is_rejected_with_a_message():
    inertia = sphere_inertia(1.0, 0.1)
    with pytest.raises(InputError, match="positive finite mass"):
        RigidBody("b", 0.0, inertia)
    with pytest.raises(InputError, match="symmetric positive definite"):
        RigidBody("b", 1.0, np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match=r"expected shape \(3, 3\)"):
        RigidBody("b", 1.0, np.ones(3))
    with pytest.raises(InputError, match="stabilization 'magic'"):
        ReferenceIntegrator([RigidBody("b", 1.0, inertia)], stabilization="magic")
    with pytest.raises(InputError, match="body index 3 out of range"):
        ReferenceIntegrator([RigidBody("b", 1.0, inertia)], [JointConstraint("fixed", None, 3, np.eye(4), np.eye(4))])
    with pytest.raises(InputError, match="type 'weld'"):
        JointConstraint("weld", None, 0, np.eye(4), np.eye(4))
    integrator = ReferenceIntegrator([RigidBody("b", 1.0, inertia)])
    with pytest.raises(InputError, match="positive finite step"):
        integrator.step(RigidState.make([[0, 0, 0]]), 0.0)
    with pytest.raises(InputError, match="non-finite"):
        RigidState.make([[0, 0, np.nan]])
