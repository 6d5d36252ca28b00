"""The hand spring evaluated at every physics step: its wrench on the part's current state, and its stability bound."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import as_unit_quaternion, as_vector3
from virdas_ros.core.stiffness import as_positive, follower_kernel
from virdas_ros.core.stiffness.law import rotation_displacement_rotvec

EXTRAPOLATION_HORIZON_S = 0.1
"""Longest stretch [s] the target is moved on with the hand's velocity: a spring older than that
(a controller starved of CPU) is held where it points, since the hand's velocity of a tenth of a
second ago no longer predicts where the hand is."""

EXPLICIT_STIFFNESS_LIMIT = 4.0
"""``s = C h^2 / m`` below which an undamped spring evaluated once per semi-implicit Euler step is stable."""


@dataclass(frozen=True)
class HandSpring:
    """The coupling spring the stiffness controller sends with a hand pose (scene frame, at the part's COM).

    ``stamp_s``: the hand pose's stamp [s]; ``target_position_m`` (3,) [m] is ``x0 + P0``,
    ``target_quat_xyzw`` (4,) the grasp orientation turned by the hand; gains after the
    stability clamp; hand velocities (3,) [m/s], [rad/s]; ``carried_force_n`` (3,) [N] a
    feed-forward force on the COM (the carried weight). ``part_name`` "" holds nothing.
    """

    part_name: str
    stamp_s: float
    target_position_m: np.ndarray
    target_quat_xyzw: np.ndarray
    force_stiffness_n_per_m: float
    torque_stiffness_nm_per_rad: float
    force_damping_n_s_per_m: float
    torque_damping_nm_s_per_rad: float
    hand_linear_velocity_m_s: np.ndarray
    hand_angular_velocity_rad_s: np.ndarray
    carried_force_n: np.ndarray
    geometric: bool = False

    @classmethod
    def validated(cls, part_name: str, stamp_s: float, target_position_m: object, target_quat_xyzw: object,
                  force_stiffness_n_per_m: float, torque_stiffness_nm_per_rad: float,
                  force_damping_n_s_per_m: float, torque_damping_nm_s_per_rad: float,
                  hand_linear_velocity_m_s: object, hand_angular_velocity_rad_s: object,
                  carried_force_n: object, geometric: bool = False) -> HandSpring:
        """A checked spring; InputError (one line) for NaN, a wrong shape, a non-unit quaternion or a negative gain."""
        what = f"hand spring on {part_name!r}"
        gains: list[float] = []
        for name, value in (("force_stiffness_n_per_m", force_stiffness_n_per_m),
                            ("torque_stiffness_nm_per_rad", torque_stiffness_nm_per_rad),
                            ("force_damping_n_s_per_m", force_damping_n_s_per_m),
                            ("torque_damping_nm_s_per_rad", torque_damping_nm_s_per_rad)):
            number = float(value)
            if not (math.isfinite(number) and number >= 0.0):
                raise InputError(f"{what}: {name} must be finite and >= 0, got {value!r}")
            gains.append(number)
        stamp = float(stamp_s)
        if not math.isfinite(stamp):
            raise InputError(f"{what}: stamp must be finite, got {stamp_s!r}")
        force_k, torque_k, force_c, torque_c = gains
        return cls(part_name, stamp, as_vector3(target_position_m, f"{what} target position"),
                   as_unit_quaternion(target_quat_xyzw, f"{what} target orientation"), force_k, torque_k, force_c, torque_c,
                   as_vector3(hand_linear_velocity_m_s, f"{what} hand linear velocity"),
                   as_vector3(hand_angular_velocity_rad_s, f"{what} hand angular velocity"),
                   as_vector3(carried_force_n, f"{what} carried force"), bool(geometric))


def retargeted(spring: HandSpring, hand_at_spring: tuple[int, np.ndarray, np.ndarray],
               hand_now: tuple[int, np.ndarray, np.ndarray]) -> HandSpring:
    """``spring`` moved on to a newer hand pose, as the controller would send it for that pose with the same gains.

    The hands are (stamp [ns], position (3,) [m], unit quaternion (4,) xyzw, scene frame): ``hand_at_spring`` the pose
    the spring was computed for, ``hand_now`` a later one (stamp greater; integer nanoseconds, since a float second
    of an epoch stamp holds no better than a quarter microsecond). The target moves by the hand's translation and
    turns by its rotation between them (``x0 + P0`` and ``hand * hand_at_grasp^-1 * part_at_grasp`` taken on from
    the spring's own target), the hand velocities are their finite difference, the gains and the carried force
    stay: the stiffness and its tuning are the controller's."""
    stamp_then_ns, position_then_m, quat_then_xyzw = hand_at_spring
    stamp_now_ns, position_now_m, quat_now_xyzw = hand_now
    if not stamp_now_ns > stamp_then_ns:
        raise InputError(f"hand spring on {spring.part_name!r}: a newer hand pose must have a later stamp, "
                         f"got {stamp_now_ns} ns after {stamp_then_ns} ns")
    dt_s = (stamp_now_ns - stamp_then_ns) * 1e-9
    translation_m = position_now_m - position_then_m
    target_quat_xyzw, _ = follower_kernel.spring_target_rotation(quat_now_xyzw, quat_then_xyzw, spring.target_quat_xyzw,
                                                               spring.target_quat_xyzw)
    return replace(spring, stamp_s=stamp_now_ns * 1e-9, target_position_m=spring.target_position_m + translation_m,
                   target_quat_xyzw=target_quat_xyzw, hand_linear_velocity_m_s=translation_m / dt_s,
                   hand_angular_velocity_rad_s=rotation_displacement_rotvec(quat_now_xyzw, quat_then_xyzw) / dt_s)


def extrapolated_s(elapsed_s: float, extrapolate: bool = True, horizon_s: float = EXTRAPOLATION_HORIZON_S) -> float:
    """How far [s] a spring's target moves on with the hand: ``elapsed_s`` up to ``horizon_s``; 0 when held
    (``extrapolate`` false, or no time since the stamp)."""
    return min(elapsed_s, horizon_s) if extrapolate and elapsed_s > 0.0 else 0.0


def spring_target(spring: HandSpring, elapsed_s: float, extrapolate: bool = True,
                  horizon_s: float = EXTRAPOLATION_HORIZON_S) -> tuple[np.ndarray, Rotation]:
    """The target ``elapsed_s`` after the spring's stamp: held, or moved on with the hand's velocity
    for at most ``horizon_s``."""
    rotation = Rotation.from_quat(spring.target_quat_xyzw)
    elapsed_s = extrapolated_s(elapsed_s, extrapolate, horizon_s)
    if elapsed_s == 0.0:
        return spring.target_position_m, rotation
    return (spring.target_position_m + elapsed_s * spring.hand_linear_velocity_m_s,
            Rotation.from_rotvec(elapsed_s * spring.hand_angular_velocity_rad_s) * rotation)


def spring_wrench(spring: HandSpring, elapsed_s: float, com_m: np.ndarray, quat_xyzw: np.ndarray,
                  linear_velocity_m_s: np.ndarray, angular_velocity_rad_s: np.ndarray,
                  extrapolate: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Force [N] and torque [N m] (3,) each, scene frame, at the COM, of ``spring`` on the part's state now.

    ``F = Cf (target - x) + D (v_hand - v) + carried``, ``tau = Cs theta k + Ds (w_hand - w)`` with
    ``theta k`` the rotation from the part's orientation to the target's. ``elapsed_s``: time since
    the spring's stamp (the target is extrapolated by it with ``extrapolate``).
    """
    target_m, target_rotation = spring_target(spring, elapsed_s, extrapolate)
    twist_error_rad = (target_rotation * Rotation.from_quat(quat_xyzw).inv()).as_rotvec()
    force_n = (spring.force_stiffness_n_per_m * (target_m - np.asarray(com_m, dtype=float))
               + spring.force_damping_n_s_per_m * (spring.hand_linear_velocity_m_s - linear_velocity_m_s)
               + spring.carried_force_n)
    torque_nm = (spring.torque_stiffness_nm_per_rad * twist_error_rad
                 + spring.torque_damping_nm_s_per_rad * (spring.hand_angular_velocity_rad_s - angular_velocity_rad_s))
    return force_n, torque_nm


def spring_wrench_compiled(spring: HandSpring, elapsed_s: float, com_m: np.ndarray, quat_xyzw: np.ndarray,
                           linear_velocity_m_s: np.ndarray, angular_velocity_rad_s: np.ndarray,
                           extrapolate: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """:func:`spring_wrench`, the same to the bit, in one compiled call (``follower_kernel.spring_wrench``): the
    physics evaluates it at every step. The arrays are float64 and one-dimensional, as the engine gives them."""
    bounded_s = extrapolated_s(elapsed_s, extrapolate)
    return follower_kernel.spring_wrench(
        spring.target_position_m, spring.target_quat_xyzw, spring.hand_linear_velocity_m_s,
        spring.hand_angular_velocity_rad_s, spring.carried_force_n, spring.force_stiffness_n_per_m,
        spring.force_damping_n_s_per_m, spring.torque_stiffness_nm_per_rad, spring.torque_damping_nm_s_per_rad,
        bounded_s, com_m, quat_xyzw, linear_velocity_m_s, angular_velocity_rad_s)


def step_matrix(stiffness: float, damping: float, inertia: float, timestep_s: float) -> np.ndarray:
    """(2, 2) map of (position error, velocity error) over one semi-implicit Euler step with the spring
    and damper evaluated on the state at the start of the step (as the physics node does)."""
    s = stiffness * timestep_s**2 / inertia
    d = damping * timestep_s / inertia
    return np.array([[1.0 - s, timestep_s * (1.0 - d)], [-s / timestep_s, 1.0 - d]])


def explicit_step_stable(stiffness: float, damping: float, inertia: float, timestep_s: float) -> bool:
    """Jury test of :func:`step_matrix`: stable iff ``0 <= d < 2``, ``s > 0`` and ``s + 2 d < 4``
    (undamped: ``C h^2 / m < 4``); ``s = C h^2 / m``, ``d = D h / m``."""
    inertia = as_positive(inertia, "inertia")
    timestep_s = as_positive(timestep_s, "timestep_s")
    s = stiffness * timestep_s**2 / inertia
    d = damping * timestep_s / inertia
    if d == 0.0:  # undamped: eigenvalues on the unit circle for 0 < s < 4 (marginal, bounded)
        return 0.0 < s < EXPLICIT_STIFFNESS_LIMIT
    return s > 0.0 and 0.0 < d < 2.0 and s + 2.0 * d < EXPLICIT_STIFFNESS_LIMIT
