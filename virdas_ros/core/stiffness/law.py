"""The spring law and its stability clamp: force and torque from elongation, and the stiffness and
damping a step can hold (docs/stiffness.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.stiffness.follower_kernel import rotation_displacements


BandStatus = Literal["below", "in", "above", "wrong_direction", "not_evaluated"]
SelectionSource = Literal["history", "other_history", "table"]
SpringKind = Literal["force", "torque"]

STIFFNESS_SAFETY_FACTOR = 1.0
"""c in ``C <= c * m / h^2``. Derivation (semi-implicit Euler, spring C and damper D acting on
the part of mass m, step h; ``s = C h^2 / m``, ``d = D h / m``): the step matrix
``[[1 - s, h (1 - d)], [-s / h, 1 - d]]`` has trace ``2 - s - d`` and determinant ``1 - d``;
the Jury conditions give stability iff ``0 < d < 2`` and ``s + 2 d < 4`` (undamped: the familiar
``omega h < 2``, ``C < 4 m / h^2``). With the damping clamp ``d <= 1`` every clamped pair
satisfies ``s + 2 d <= 3 < 4``; ``s = d = 1`` is dead-beat (both eigenvalues 0). The same
clamp is stable for a force held over the step and integrated exactly (zero-order hold,
stable iff ``s / 2 < d < 2``) whenever damping is on, since ``d = 2 zeta sqrt(s) > s / 2`` for
``s <= 1`` and ``zeta >= 0.25``. So c = 1 leaves a factor 4 to the undamped limit."""

DAMPING_SAFETY_FACTOR = 1.0
"""Damping clamp ``D <= DAMPING_SAFETY_FACTOR * m / h`` (``d <= 1``, see above)."""

DELAY_STIFFNESS_FACTOR = 0.25
DELAY_DAMPING_FACTOR = 0.7
"""Clamp for a coupling whose wrench reacts to the part's motion only after a delay tau (the
part state's age plus the time the wrench is held; in a node graph this, not the physics step,
is what limits stability). For ``m s^2 + (D s + C) exp(-s tau) = 0`` the delay acts to first
order as negative damping ``C tau`` and as a lag on the damper: stability needs ``D > C tau``
and ``D tau / m < 1``. ``C <= 0.25 m / tau^2`` with ``D = 2 zeta sqrt(C m)``, ``zeta = 0.7``,
clamped to ``D <= 0.7 m / tau``, gives ``C tau = 0.25 m / tau < D = 0.7 m / tau`` and
``D tau / m <= 0.7``. Checked against a delayed point-mass loop in the tests."""


# -- boundary validation --------------------------------------------------------------------


def as_positive(value: object, what: str) -> float:
    """``value`` as a finite float > 0."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be a number, got {value!r}") from exc
    if not math.isfinite(number) or number <= 0.0:
        raise InputError(f"{what} must be finite and > 0, got {number!r}")
    return number


def smallest_principal_inertia_kg_m2(inertia_kg_m2: object) -> float:
    """Smallest principal moment (kg m^2) of a scalar, (3,) principal moments, or (3, 3) symmetric tensor.

    The stability clamp of the torsion spring uses it: the least inertia is the axis that
    goes unstable first.
    """
    try:
        inertia = np.asarray(inertia_kg_m2, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"inertia_kg_m2 must be numeric, got {inertia_kg_m2!r}") from exc
    if not np.all(np.isfinite(inertia)):
        raise InputError(f"inertia_kg_m2 must be finite, got {inertia.tolist()}")
    if inertia.shape == ():
        moments = np.array([float(inertia)])
    elif inertia.shape == (3,):
        moments = inertia
    elif inertia.shape == (3, 3):
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-12):
            raise InputError(f"inertia_kg_m2 tensor must be symmetric, got {inertia.tolist()}")
        moments = np.linalg.eigvalsh(inertia)
    else:
        raise InputError(f"inertia_kg_m2 must be a scalar, shape (3,) or (3, 3), got shape {inertia.shape}")
    smallest = float(np.min(moments))
    if smallest <= 0.0:
        raise InputError(f"inertia_kg_m2 must be positive definite, got principal moments {moments.tolist()}")
    return smallest


# -- the spring law -------------------------------------------------------------------------


def rotation_displacement_rotvec(now_xyzw: np.ndarray, then_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vector ``theta0 * k0`` (3,) rad, world frame, of ``now * then^-1``, the short way (theta0 <= pi).

    ``now_xyzw`` and ``then_xyzw`` are (4,) unit quaternions (xyzw) of a frame to world, or (k, 4)
    stacks of them for k rotation vectors (k, 3) in one call. Compiled (``follower_kernel``), scipy's formulas.
    """
    now = np.ascontiguousarray(now_xyzw, dtype=float)
    then = np.ascontiguousarray(then_xyzw, dtype=float)
    if now.ndim == 1:
        return rotation_displacements(now.reshape(1, 4), then.reshape(1, 4))[0]
    return rotation_displacements(now, then)


def spring_force_n(stiffness_n_per_m: float, elongation_m: np.ndarray) -> np.ndarray:
    """The paper's ``F = Cf * P0``: force (3,) N of a zero-length spring stretched by ``elongation_m`` (3,) m."""
    return float(stiffness_n_per_m) * np.asarray(elongation_m, dtype=float)


def torsion_torque_nm(stiffness_nm_per_rad: float, rotvec_rad: np.ndarray) -> np.ndarray:
    """The paper's ``tau = Cs * theta0`` about ``k0``: torque (3,) N m for a twist ``theta0 * k0`` (3,) rad."""
    return float(stiffness_nm_per_rad) * np.asarray(rotvec_rad, dtype=float)


@dataclass(frozen=True)
class CouplingGains:
    """Stiffness and damping actually applied after the stability clamp."""

    stiffness: float
    damping: float
    stiffness_clamped: bool
    damping_clamped: bool

    @property
    def clamp_active(self) -> bool:
        """True when the clamp changed the stiffness or the damping."""
        return self.stiffness_clamped or self.damping_clamped


def stiffness_limit(inertia: float, timestep_s: float, safety_factor: float = STIFFNESS_SAFETY_FACTOR) -> float:
    """Largest stable stiffness ``c * m / h^2`` (N/m for a mass in kg, N m/rad for an inertia in kg m^2)."""
    return safety_factor * inertia / timestep_s**2


def clamp_coupling(
    stiffness: float,
    damping_ratio: float,
    inertia: float,
    timestep_s: float,
    clamp: bool = True,
    stiffness_factor: float = STIFFNESS_SAFETY_FACTOR,
    damping_factor: float = DAMPING_SAFETY_FACTOR,
) -> CouplingGains:
    """Clamp a spring to ``C <= c m / h^2`` and give it damping ``D = 2 zeta sqrt(C m)`` clamped to ``D <= m / h``.

    ``inertia`` is the mass (kg) for the linear spring or the smallest principal moment
    (kg m^2) for the torsion spring; ``timestep_s`` the step h over which the force acts.
    """
    used_stiffness = stiffness
    stiffness_clamped = False
    if clamp:
        limit = stiffness_limit(inertia, timestep_s, stiffness_factor)
        if stiffness > limit:
            used_stiffness, stiffness_clamped = limit, True
    damping = 2.0 * damping_ratio * math.sqrt(used_stiffness * inertia)
    damping_clamped = False
    if clamp:
        damping_limit = damping_factor * inertia / timestep_s
        if damping > damping_limit:
            damping, damping_clamped = damping_limit, True
    return CouplingGains(used_stiffness, damping, stiffness_clamped, damping_clamped)


# -- history stiffness and the paper's selection rule --------------------------------------
