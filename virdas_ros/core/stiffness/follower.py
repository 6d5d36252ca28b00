"""A free part of the grasped mass driven by the same coupling: what a settled window looks like."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.stiffness.follower_kernel import finite_and_near, follow_spring
from virdas_ros.core.stiffness.law import CouplingGains

_FAR_M = 1e3  # a follower this far from its target has diverged


@dataclass(frozen=True)
class _Sample:
    t_s: float
    hand_position_m: np.ndarray
    part_position_m: np.ndarray
    hand_quat_xyzw: np.ndarray
    part_quat_xyzw: np.ndarray
    follower_position_m: np.ndarray
    follower_quat_xyzw: np.ndarray


@dataclass(frozen=True)
class _FollowerState:
    t_s: float
    position_m: np.ndarray
    velocity_m_per_s: np.ndarray
    rotation: Rotation
    angular_velocity_rad_per_s: np.ndarray


class _Follower:
    """A free rigid body of the grasped part's mass and smallest inertia, pulled by the same spring
    and damper as the part (the gains actually used, after the clamp), seeing its own state the
    loop delay late and holding each wrench until the next update, integrated exactly over the hold.

    It tells the band evaluation what the coupling's dynamics alone do over a window: a free part
    that follows the hand perfectly well still lags while the hand accelerates and runs ahead while
    it brakes (by about ``(tau^2 / 2 - m / C) a + tau v``, tau the loop delay), which a window's
    beta/alpha reads as "too soft" or "too stiff". It starts at the first update following the
    hand at its pose and velocity (a part that was being carried along), so a uniform hand motion
    is settled from the start.
    """

    def __init__(self) -> None:
        self.states: deque[_FollowerState] = deque()
        self.force_n = np.zeros(3)
        self.torque_nm = np.zeros(3)
        self.spring: tuple | None = None  # the spring of the last update, for step_in_physics

    def step_in_physics(self, time_s: float, dt_s: float, mass_kg: float, inertia_kg_m2: float, timestep_s: float,
                        target_position_m: np.ndarray, target_rotation: Rotation, hand_velocity: np.ndarray,
                        hand_angular_velocity: np.ndarray, force_gains: CouplingGains,
                        torque_gains: CouplingGains) -> _FollowerState:
        """Advance to ``time_s`` as the physics does: the previous update's spring, its target moved on with
        that update's hand velocity, evaluated at every step of ``timestep_s`` (semi-implicit Euler, one
        compiled call: follower_kernel); then keep this update's spring for the next interval."""
        if self.states and self.spring is not None:
            last = self.states[-1]
            target_m, target_rot, hand_v, hand_w, gains_f, gains_t = self.spring
            steps = max(1, min(1000, int(round(dt_s / timestep_s))))
            position, velocity, quat, angular_velocity = follow_spring(
                last.position_m, last.velocity_m_per_s, last.rotation.as_quat(), last.angular_velocity_rad_per_s,
                target_m, target_rot.as_quat(), hand_v, hand_w, float(gains_f.stiffness), float(gains_f.damping),
                float(gains_t.stiffness), float(gains_t.damping), float(mass_kg), float(inertia_kg_m2),
                dt_s / steps, steps)
            # far off or not finite (an unclamped coupling may diverge, as the part would): start again, following
            if finite_and_near(position, velocity, angular_velocity, np.asarray(target_position_m, dtype=float), _FAR_M):
                # one Rotation per update, not per step
                self.states = deque([_FollowerState(time_s, position, velocity, Rotation.from_quat(quat),
                                                    angular_velocity)])
            else:
                self.states.clear()
        if not self.states:
            self.states.append(_FollowerState(time_s, np.array(target_position_m, dtype=float),
                                              np.array(hand_velocity, dtype=float), target_rotation,
                                              np.array(hand_angular_velocity, dtype=float)))
        self.spring = (np.array(target_position_m, dtype=float), target_rotation, np.array(hand_velocity, dtype=float),
                       np.array(hand_angular_velocity, dtype=float), force_gains, torque_gains)
        return self.states[-1]

    def seen(self, time_s: float, delay_s: float) -> _FollowerState:
        """The newest state at least ``delay_s`` old (the oldest kept if none is)."""
        while len(self.states) > 1 and self.states[1].t_s <= time_s - delay_s:
            self.states.popleft()
        return self.states[0]

    def step(self, time_s: float, dt_s: float, mass_kg: float, inertia_kg_m2: float, target_position_m: np.ndarray,
             target_rotation: Rotation, hand_velocity: np.ndarray, hand_angular_velocity: np.ndarray,
             force_gains: CouplingGains, torque_gains: CouplingGains, delay_s: float) -> _FollowerState:
        """Advance to ``time_s`` under the wrench held since the last update, then compute the next one."""
        if self.states:
            last = self.states[-1]
            velocity = last.velocity_m_per_s + dt_s * self.force_n / mass_kg
            position = last.position_m + dt_s * last.velocity_m_per_s + 0.5 * dt_s**2 * self.force_n / mass_kg
            angular_velocity = last.angular_velocity_rad_per_s + dt_s * self.torque_nm / inertia_kg_m2
            rotation = Rotation.from_rotvec(0.5 * dt_s * (last.angular_velocity_rad_per_s + angular_velocity)) * last.rotation
            state = _FollowerState(time_s, position, velocity, rotation, angular_velocity)
            # one sum: any NaN or inf (or an overflow, far off anyway) makes it non-finite
            finite = math.isfinite(float(position.sum() + velocity.sum() + angular_velocity.sum()))
            # far off (an unclamped coupling may diverge, as the part would): start again, following
            if not finite or float(np.linalg.norm(position - target_position_m)) > _FAR_M:
                self.states.clear()
        if not self.states:
            state = _FollowerState(time_s, np.array(target_position_m, dtype=float), np.array(hand_velocity, dtype=float),
                                   target_rotation, np.array(hand_angular_velocity, dtype=float))
        self.states.append(state)
        seen = self.seen(time_s, delay_s)
        with np.errstate(over="ignore", invalid="ignore"):
            self.force_n = (force_gains.stiffness * (target_position_m - seen.position_m)
                            + force_gains.damping * (hand_velocity - seen.velocity_m_per_s))
            self.torque_nm = (torque_gains.stiffness * (target_rotation * seen.rotation.inv()).as_rotvec()
                              + torque_gains.damping * (hand_angular_velocity - seen.angular_velocity_rad_per_s))
        return seen
