"""The follower's integration over one update interval compiled with numba, on quaternions (and the
update's rotation displacements, and the physics' evaluation of the hand spring, with the same formulas).

``_Follower.step_in_physics`` integrates the free part step by step as the physics does (1 ms
steps, so 10 of them per 100 Hz hand pose), and each step with scipy's ``Rotation`` (a relative
rotation, its rotation vector, two exponentials, three products) costs about 10 us an operation:
the largest single cost of the controller's update. Here the whole interval is one compiled call.
Quaternions are xyzw and every formula is scipy's (``Rotation.from_rotvec``, ``as_rotvec``,
``*`` and its normalisation, ``inv``), so the results agree with the ``Rotation`` loop to rounding.
Compiled once per machine (``cache=True`` keeps the machine code next to this file, or in numba's
user cache when that is read-only); ``error_model="numpy"``: a zero mass or inertia gives inf and
NaN, as the numpy loop did, for the follower's finite check to catch.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def _compose(p, q, out):
    """``out`` = p * q normalised, as ``Rotation.from_quat(p) * Rotation.from_quat(q)`` (xyzw)."""
    x = p[3] * q[0] + q[3] * p[0] + (p[1] * q[2] - p[2] * q[1])
    y = p[3] * q[1] + q[3] * p[1] + (p[2] * q[0] - p[0] * q[2])
    z = p[3] * q[2] + q[3] * p[2] + (p[0] * q[1] - p[1] * q[0])
    w = p[3] * q[3] - p[0] * q[0] - p[1] * q[1] - p[2] * q[2]
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    out[0] = x / norm
    out[1] = y / norm
    out[2] = z / norm
    out[3] = w / norm


@njit(cache=True, error_model="numpy")
def _from_rotvec(x, y, z, out):
    """``out`` = the quaternion of rotation vector (x, y, z) [rad], as ``Rotation.from_rotvec`` (a
    series below 1 mrad, where sin(angle / 2) / angle loses digits)."""
    angle = np.sqrt(x * x + y * y + z * z)
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 0.5 - angle2 / 48 + angle2 * angle2 / 3840
    else:
        scale = np.sin(angle / 2) / angle
    out[0] = scale * x
    out[1] = scale * y
    out[2] = scale * z
    out[3] = np.cos(angle / 2)


@njit(cache=True, error_model="numpy")
def _as_rotvec(q, out):
    """``out`` = the rotation vector [rad] of quaternion q, as ``Rotation.as_rotvec``: the shorter
    rotation (q and -q are the same one; w >= 0 gives an angle in [0, pi]), a series below 1 mrad.
    At a half turn (w = 0) scipy's canonical sign, the first non-zero of x, y, z positive, picks
    which of the two opposite vectors: a spring torque there depends on it."""
    flip = q[3] < 0 or (q[3] == 0 and (q[0] < 0 or (q[0] == 0 and (q[1] < 0 or (q[1] == 0 and q[2] < 0)))))
    sign = -1.0 if flip else 1.0
    x, y, z, w = sign * q[0], sign * q[1], sign * q[2], sign * q[3]
    angle = 2 * np.arctan2(np.sqrt(x * x + y * y + z * z), w)
    if angle <= 1e-3:
        angle2 = angle * angle
        scale = 2 + angle2 / 12 + 7 * angle2 * angle2 / 2880
    else:
        scale = angle / np.sin(angle / 2)
    out[0] = scale * x
    out[1] = scale * y
    out[2] = scale * z


@njit(cache=True, error_model="numpy")
def follow_spring(position_m, velocity_m_per_s, quat_xyzw, angular_velocity_rad_per_s, target_position_m,
                  target_quat_xyzw, hand_velocity_m_per_s, hand_angular_velocity_rad_per_s, force_stiffness_n_per_m,
                  force_damping_n_s_per_m, torque_stiffness_nm_per_rad, torque_damping_nm_s_per_rad, mass_kg,
                  inertia_kg_m2, step_s, steps):
    """A free body pulled by a spring and damper to a target moving with the hand, ``steps`` steps of
    ``step_s`` of semi-implicit Euler (velocities first, then the pose with the new velocities); the
    target moves on by ``step_s`` of hand motion each step. The inputs stay as they are; returns the
    new position [m], velocity [m/s], quaternion (xyzw) and angular velocity [rad/s]."""
    position = position_m.copy()
    velocity = velocity_m_per_s.copy()
    quat = quat_xyzw.copy()
    angular_velocity = angular_velocity_rad_per_s.copy()
    target_quat = target_quat_xyzw.copy()
    inverse = np.empty(4)
    relative = np.empty(4)
    twist = np.empty(3)
    step_turn = np.empty(4)
    # the target's turn over one step, applied step after step
    turn = np.empty(4)
    _from_rotvec(step_s * hand_angular_velocity_rad_per_s[0], step_s * hand_angular_velocity_rad_per_s[1],
                 step_s * hand_angular_velocity_rad_per_s[2], turn)
    for k in range(steps):
        elapsed_s = k * step_s
        inverse[0], inverse[1], inverse[2], inverse[3] = -quat[0], -quat[1], -quat[2], quat[3]
        _compose(target_quat, inverse, relative)
        _as_rotvec(relative, twist)
        for a in range(3):
            force = (force_stiffness_n_per_m * (target_position_m[a] + elapsed_s * hand_velocity_m_per_s[a] - position[a])
                     + force_damping_n_s_per_m * (hand_velocity_m_per_s[a] - velocity[a]))
            torque = (torque_stiffness_nm_per_rad * twist[a]
                      + torque_damping_nm_s_per_rad * (hand_angular_velocity_rad_per_s[a] - angular_velocity[a]))
            velocity[a] = velocity[a] + step_s * force / mass_kg
            position[a] = position[a] + step_s * velocity[a]
            angular_velocity[a] = angular_velocity[a] + step_s * torque / inertia_kg_m2
        _from_rotvec(step_s * angular_velocity[0], step_s * angular_velocity[1], step_s * angular_velocity[2], step_turn)
        _compose(step_turn, quat, quat)
        _compose(turn, target_quat, target_quat)
    return position, velocity, quat, angular_velocity


@njit(cache=True, error_model="numpy")
def finite_and_near(position_m, velocity_m_per_s, angular_velocity_rad_per_s, target_position_m, max_distance_m):
    """True when the state is finite (one sum: any NaN or inf, or an overflow, makes it non-finite) and
    the body within ``max_distance_m`` of the target (an unclamped coupling may diverge, as the part
    would): the numpy test it replaces, at a tenth of its cost (0.4 us against 4 us)."""
    total = (position_m[0] + position_m[1] + position_m[2]) + (velocity_m_per_s[0] + velocity_m_per_s[1]
                                                               + velocity_m_per_s[2]) \
        + (angular_velocity_rad_per_s[0] + angular_velocity_rad_per_s[1] + angular_velocity_rad_per_s[2])
    distance2 = 0.0
    for a in range(3):
        distance2 += (position_m[a] - target_position_m[a]) * (position_m[a] - target_position_m[a])
    return np.isfinite(total) and not np.sqrt(distance2) > max_distance_m


@njit(cache=True, error_model="numpy")
def rotation_displacements(now_xyzw, then_xyzw):
    """Rotation vectors (k, 3) [rad] of ``now[i] * then[i]^-1`` for (k, 4) stacks of quaternions (xyzw), the
    short way: ``(Rotation.from_quat(now) * Rotation.from_quat(then).inv()).as_rotvec()`` (each input
    normalised, as ``from_quat`` does), without the 20 us of building scipy objects for three rotations."""
    count = now_xyzw.shape[0]
    out = np.empty((count, 3))
    now = np.empty(4)
    then_inverse = np.empty(4)
    relative = np.empty(4)
    turn = np.empty(3)
    for i in range(count):
        now_norm = np.sqrt(now_xyzw[i, 0] ** 2 + now_xyzw[i, 1] ** 2 + now_xyzw[i, 2] ** 2 + now_xyzw[i, 3] ** 2)
        then_norm = np.sqrt(then_xyzw[i, 0] ** 2 + then_xyzw[i, 1] ** 2 + then_xyzw[i, 2] ** 2 + then_xyzw[i, 3] ** 2)
        for a in range(4):
            now[a] = now_xyzw[i, a] / now_norm
            then_inverse[a] = (then_xyzw[i, a] if a == 3 else -then_xyzw[i, a]) / then_norm
        _compose(now, then_inverse, relative)
        _as_rotvec(relative, turn)
        out[i, 0], out[i, 1], out[i, 2] = turn[0], turn[1], turn[2]
    return out


@njit(cache=True, error_model="numpy")
def _normalised(q, out, conjugate):
    """``out`` = q / |q| (as ``Rotation.from_quat``), its inverse (x, y, z negated) with ``conjugate``."""
    norm = np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    sign = -1.0 if conjugate else 1.0
    out[0], out[1], out[2], out[3] = sign * q[0] / norm, sign * q[1] / norm, sign * q[2] / norm, q[3] / norm


@njit(cache=True, error_model="numpy")
def spring_target_rotation(hand_xyzw, hand_at_grasp_xyzw, part_at_grasp_xyzw, part_xyzw):
    """The spring's target orientation ``hand * hand_at_grasp^-1 * part_at_grasp`` (xyzw: the grasp orientation
    turned by the hand) and the rotation vector [rad] from the part to it, ``(target * part^-1).as_rotvec()``:
    scipy's formulas and order of operations, without the Rotation objects of one update (about 40 us)."""
    hand, grasp_inverse, part_at_grasp, part_inverse = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    _normalised(hand_xyzw, hand, False)
    _normalised(hand_at_grasp_xyzw, grasp_inverse, True)
    _normalised(part_at_grasp_xyzw, part_at_grasp, False)
    _normalised(part_xyzw, part_inverse, True)
    turn, target, relative, twist = np.empty(4), np.empty(4), np.empty(4), np.empty(3)
    _compose(hand, grasp_inverse, turn)
    _compose(turn, part_at_grasp, target)
    _compose(target, part_inverse, relative)
    _as_rotvec(relative, twist)
    return target, twist


@njit(cache=True, error_model="numpy")
def spring_wrench(target_position_m, target_xyzw, hand_velocity_m_per_s, hand_angular_velocity_rad_per_s, carried_force_n,
                  force_stiffness_n_per_m, force_damping_n_s_per_m, torque_stiffness_nm_per_rad, torque_damping_nm_s_per_rad,
                  elapsed_s, com_m, quat_xyzw, velocity_m_per_s, angular_velocity_rad_per_s):
    """``core/coupling.spring_wrench`` compiled: force [N] and torque [N m] of a hand spring on a part's state, the
    target moved on by ``elapsed_s`` of the hand's velocities when that is > 0 (the caller bounds it), with scipy's
    formulas and order of operations (the physics evaluates it at every step: about 40 us with Rotation objects)."""
    target, turn, moved, part_inverse, relative, twist = (np.empty(4), np.empty(4), np.empty(4), np.empty(4),
                                                         np.empty(4), np.empty(3))
    position = target_position_m.copy()
    _normalised(target_xyzw, target, False)
    if elapsed_s > 0.0:
        for a in range(3):
            position[a] = target_position_m[a] + elapsed_s * hand_velocity_m_per_s[a]
        _from_rotvec(elapsed_s * hand_angular_velocity_rad_per_s[0], elapsed_s * hand_angular_velocity_rad_per_s[1],
                     elapsed_s * hand_angular_velocity_rad_per_s[2], turn)
        _compose(turn, target, moved)
        target[:] = moved
    _normalised(quat_xyzw, part_inverse, True)
    _compose(target, part_inverse, relative)
    _as_rotvec(relative, twist)
    force, torque = np.empty(3), np.empty(3)
    for a in range(3):
        force[a] = (force_stiffness_n_per_m * (position[a] - com_m[a])
                    + force_damping_n_s_per_m * (hand_velocity_m_per_s[a] - velocity_m_per_s[a]) + carried_force_n[a])
        torque[a] = (torque_stiffness_nm_per_rad * twist[a]
                     + torque_damping_nm_s_per_rad * (hand_angular_velocity_rad_per_s[a] - angular_velocity_rad_per_s[a]))
    return force, torque


_warm = False


def warm_up() -> None:
    """Compile the kernels (or load it from numba's cache) with the argument types ``_Follower`` passes;
    tools/setup.sh runs it, and every ``StiffnessController`` calls it (once per process), so that no
    hand pose waits for numba. (test_follower_kernel checks that a real update adds no other signature.)"""
    global _warm
    if _warm:
        return
    zero, quat = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])
    follow_spring(zero, zero, quat, zero, zero, quat, zero, zero, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1e-3, 1)
    finite_and_near(zero, zero, zero, zero, 1e3)
    rotation_displacements(np.tile(quat, (3, 1)), np.tile(quat, (3, 1)))
    spring_target_rotation(quat, quat, quat, quat)
    spring_wrench(zero, quat, zero, zero, zero, 1.0, 1.0, 1.0, 1.0, 0.0, zero, quat, zero, zero)
    _warm = True


KERNELS = (follow_spring, finite_and_near, rotation_displacements, spring_target_rotation, spring_wrench)

