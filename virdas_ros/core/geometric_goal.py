"""Geometric mode's motion: the pose a hand wrench asks for, and a part's step toward a goal pose (no rclpy).

In geometric mode the stiffness controller sends ``F = Cf P0`` and ``tau = Cs theta0 k0``, measured
from the part's pose at the grasp: the goal is that pose moved by ``F / Cf`` and turned by
``tau / Cs`` (:func:`wrench_goal`). The part approaches its goal as a first-order lag of time
constant ``tau_s``: each step of ``h`` it is commanded the fraction ``min(1, h / tau_s)`` of the way
that is left (:func:`approach_fraction`, :func:`step_toward`), which the engine realizes within its
joints' free motion (``command_displacement``).

Poses are (4, 4) COM frames in the scene frame; a goal is (position [m], scipy Rotation).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def wrench_goal(grasp_com2world: np.ndarray, force_n: np.ndarray, torque_nm: np.ndarray,
                force_stiffness_n_per_m: float, torque_stiffness_nm_per_rad: float) -> tuple[np.ndarray, Rotation]:
    """The goal pose a hand wrench asks for: the COM pose at the grasp ``grasp_com2world`` moved by
    ``F / Cf`` and turned by ``tau / Cs``; ``force_n`` and ``torque_nm`` at the COM, in the scene frame."""
    goal_m = grasp_com2world[:3, 3] + force_n / force_stiffness_n_per_m
    goal_rotation = Rotation.from_rotvec(torque_nm / torque_stiffness_nm_per_rad) \
        * Rotation.from_matrix(grasp_com2world[:3, :3])
    return goal_m, goal_rotation


def approach_fraction(timestep_s: float, time_constant_s: float) -> float:
    """The fraction of the way to its goal a part is commanded per step: ``min(1, h / tau)``."""
    return min(1.0, timestep_s / time_constant_s)


def step_toward(com2world: np.ndarray, goal_m: np.ndarray, goal_rotation: Rotation,
                fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The displacement (translation [m], rotation vector [rad], scene frame) that covers ``fraction``
    of the way from the COM pose ``com2world`` to the goal."""
    rotation_to_goal = (goal_rotation * Rotation.from_matrix(com2world[:3, :3]).inv()).as_rotvec()
    return fraction * (goal_m - com2world[:3, 3]), fraction * rotation_to_goal
