"""Variable-stiffness spring from hand displacement to assembly wrench: selection, tuning, stability clamp."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import ClassVar, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError, StiffnessError
from virdas_ros.core.experience import ExperienceRow, ExperienceTable
from virdas_ros.core.geometry import Pose, as_pose, as_twist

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


def smallest_principal_inertia_kgm2(inertia_kgm2: object) -> float:
    """Smallest principal moment (kg m^2) of a scalar, (3,) principal moments, or (3, 3) symmetric tensor.

    The stability clamp of the torsion spring uses it: the least inertia is the axis that
    goes unstable first.
    """
    try:
        inertia = np.asarray(inertia_kgm2, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"inertia_kgm2 must be numeric, got {inertia_kgm2!r}") from exc
    if not np.all(np.isfinite(inertia)):
        raise InputError(f"inertia_kgm2 must be finite, got {inertia.tolist()}")
    if inertia.shape == ():
        moments = np.array([float(inertia)])
    elif inertia.shape == (3,):
        moments = inertia
    elif inertia.shape == (3, 3):
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-12):
            raise InputError(f"inertia_kgm2 tensor must be symmetric, got {inertia.tolist()}")
        moments = np.linalg.eigvalsh(inertia)
    else:
        raise InputError(f"inertia_kgm2 must be a scalar, shape (3,) or (3, 3), got shape {inertia.shape}")
    smallest = float(np.min(moments))
    if smallest <= 0.0:
        raise InputError(f"inertia_kgm2 must be positive definite, got principal moments {moments.tolist()}")
    return smallest


# -- the spring law -------------------------------------------------------------------------


def rotation_displacement_rotvec(now_xyzw: np.ndarray, then_xyzw: np.ndarray) -> np.ndarray:
    """Rotation vector ``theta0 * k0`` (3,) rad, world frame, of ``now * then^-1``, the short way (theta0 <= pi).

    ``now_xyzw`` and ``then_xyzw`` are (4,) unit quaternions (xyzw) of a frame to world, or (k, 4)
    stacks of them for k rotation vectors (k, 3) in one scipy evaluation (cheaper than k calls).
    """
    return (Rotation.from_quat(now_xyzw) * Rotation.from_quat(then_xyzw).inv()).as_rotvec()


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


@dataclass
class PartHistory:
    """History stiffnesses of one part in the scene; 0 means none.

    ``h1``/``h2``: translational spring, free/constrained space (N/m); ``hs1``/``hs2``: the
    torsion spring (N m/rad), selected by the same rule.
    """

    h1_n_per_m: float = 0.0
    h2_n_per_m: float = 0.0
    hs1_nm_per_rad: float = 0.0
    hs2_nm_per_rad: float = 0.0


@dataclass(frozen=True)
class Selection:
    """Outcome of the selection rule for one space: the stiffness to use and the new history values."""

    stiffness: float
    history_same: float
    history_other: float
    source: SelectionSource


def select_stiffness(history_same: float, history_other: float, table_stiffness: float) -> Selection:
    """The paper's rule on grasp, for the space the part is in ("same") and the other one.

    Free space (same = H1, other = H2, table = C1_m), constrained space the mirror image
    (same = H2, other = H1, table = C2_m), exactly as written:

    1. ``H_same != 0``: use it; nothing changes.
    2. else ``H_other != 0``: use it and set ``H_same`` to it.
    3. else use the table stiffness of the part's mass class and set ``H_same`` to it.

    ``H_other`` is never changed.
    """
    if history_same != 0.0:
        return Selection(history_same, history_same, history_other, "history")
    if history_other != 0.0:
        return Selection(history_other, history_other, history_other, "other_history")
    return Selection(table_stiffness, table_stiffness, history_other, "table")


# -- the band evaluation --------------------------------------------------------------------


@dataclass(frozen=True)
class BandEvaluation:
    """One comparison of the part's actual displacement beta with the commanded displacement alpha.

    ``alpha``: length of the commanded displacement (after projection on the free motion,
    if one was given), m or rad; ``beta``: the actual displacement projected on the
    commanded direction; ``ratio = beta / alpha`` (NaN when not evaluated);
    ``free_fraction``: share of the command inside the free motion (1 without a basis).
    """

    status: BandStatus
    ratio: float
    alpha: float
    beta: float
    free_fraction: float
    direction: np.ndarray
    expected_ratio: float = math.nan
    """The ratio a free part following the hand under the same coupling would have over the same
    window (NaN if not known); far from 1, the window was a transient and is not evaluated."""


def settled_evaluation(evaluation: BandEvaluation, expected_displacement: np.ndarray,
                       tolerance: float) -> BandEvaluation:
    """``evaluation`` if its window is settled, else "not_evaluated" (ratio kept, for the record).

    ``expected_displacement`` (3,): the displacement over the same window of a free part that
    follows the hand under the same coupling (see :class:`_Follower`). Its ratio on the commanded
    direction is the ratio the coupling's dynamics alone give: lag while the hand accelerates,
    lead while it brakes and, with a loop delay, the part running ahead of the stale state the
    spring reacts to. When that ratio is off 1 by more than ``tolerance``, the part's ratio over
    the window measures the transient, not whether the spring is too stiff or too soft (lowering
    the stiffness makes the lead at a stop larger, not smaller), so the paper's rule, which
    compares the displacement a force produced, is not applied to it. "wrong_direction" and
    "not_evaluated" pass unchanged.
    """
    if evaluation.status in ("not_evaluated", "wrong_direction"):
        return evaluation
    expected = float(np.asarray(expected_displacement, dtype=float) @ evaluation.direction) / evaluation.alpha
    if not math.isfinite(expected) or abs(expected - 1.0) > tolerance:
        return BandEvaluation("not_evaluated", evaluation.ratio, evaluation.alpha, evaluation.beta,
                              evaluation.free_fraction, evaluation.direction, expected)
    return BandEvaluation(evaluation.status, evaluation.ratio, evaluation.alpha, evaluation.beta,
                          evaluation.free_fraction, evaluation.direction, expected)


def _check_basis(basis: object, what: str) -> np.ndarray:
    try:
        array = np.asarray(basis, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be numeric, got {basis!r}") from exc
    if array.ndim == 1 and array.shape == (0,):
        array = array.reshape(0, 3)
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] > 3:
        raise InputError(f"{what} must have shape (k, 3) with 0 <= k <= 3, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{what} must be finite, got {array.tolist()}")
    if array.shape[0] and not np.allclose(array @ array.T, np.eye(array.shape[0]), atol=1e-6):
        raise InputError(f"{what} rows must be orthonormal, got {array.tolist()}")
    return array


def evaluate_band(
    commanded: np.ndarray,
    actual: np.ndarray,
    min_commanded: float,
    free_basis: np.ndarray | None = None,
    band: tuple[float, float] = (0.8, 1.1),
    free_fraction_min: float = 0.5,
    orthogonal_cos_max: float = 0.5,
    moved_fraction_min: float = 0.25,
) -> BandEvaluation:
    """Classify ``beta / alpha`` for a commanded (3,) and an actual (3,) displacement (m, or rotation vectors in rad).

    - ``|commanded| < min_commanded``: "not_evaluated" (the hand barely moved; alpha ~ 0).
    - With ``free_basis`` (k, 3) orthonormal rows spanning the part's free motion (k = 0: no
      free motion), the command is projected on it; if less than ``free_fraction_min`` of it
      is free, "wrong_direction" (the joint blocks the commanded direction). Otherwise alpha
      and the direction are those of the projected command.
    - ``ratio < band[0]``: "wrong_direction" if the part did move (``|actual| >= moved_fraction_min * alpha``) but
      roughly sideways (between 60 and 120 deg from the command, ``|beta| < orthogonal_cos_max * |actual|``);
      else "below" (too soft: lagging, held back, or recoiling).
    - ``ratio > band[1]``: "above"; otherwise "in".
    """
    commanded = np.asarray(commanded, dtype=float)
    actual = np.asarray(actual, dtype=float)
    length = float(np.linalg.norm(commanded))
    if length < min_commanded or length == 0.0:
        return BandEvaluation("not_evaluated", math.nan, length, math.nan, math.nan, np.zeros(3))
    free_fraction = 1.0
    command = commanded
    if free_basis is not None:
        command = free_basis.T @ (free_basis @ commanded)
        free_fraction = float(np.linalg.norm(command)) / length
    if free_fraction < free_fraction_min:
        direction = commanded / length
        beta = float(actual @ direction)
        return BandEvaluation("wrong_direction", beta / length, length, beta, free_fraction, direction)
    alpha = float(np.linalg.norm(command))
    direction = command / alpha
    beta = float(actual @ direction)
    ratio = beta / alpha
    status: BandStatus
    if ratio < band[0]:
        actual_length = float(np.linalg.norm(actual))
        moved = actual_length >= moved_fraction_min * alpha
        sideways = abs(beta) < orthogonal_cos_max * actual_length
        status = "wrong_direction" if moved and sideways else "below"
    elif ratio > band[1]:
        status = "above"
    else:
        status = "in"
    return BandEvaluation(status, ratio, alpha, beta, free_fraction, direction)


# -- controller data ------------------------------------------------------------------------


@dataclass(frozen=True)
class FreeMotion:
    """The part's free motion from its joints, world frame, for telling a blocked command from a soft spring.

    ``translation_basis_world`` (k, 3), ``rotation_basis_world`` (j, 3): orthonormal rows
    spanning the free translations and rotation axes; None = unknown (no projection).
    """

    translation_basis_world: np.ndarray | None = None
    rotation_basis_world: np.ndarray | None = None


@dataclass(frozen=True)
class StiffnessConfig:
    """Parameters of the controller (SI units). See docs/stiffness.md for the reasoning."""

    timestep_s: float = 1.0 / 240.0
    """Step h the wrench acts over (the physics step); a longer measured update interval is used instead."""
    damping_ratio: float = 0.7
    """zeta of ``D = 2 zeta sqrt(C m)``; 0 turns damping off."""
    clamp_enabled: bool = True
    tuning_enabled: bool = True
    band_low: float = 0.8
    band_high: float = 1.1
    window_s: float = 0.3
    """Length of the sliding window over which alpha and beta are measured."""
    min_commanded_translation_m: float = 0.005
    min_commanded_rotation_rad: float = 0.05
    settle_time_s: float = 0.5
    """In-band time (summed over evaluated updates, no out-of-band evaluation between) that commits a stiffness."""
    raise_factor: float = 1.5
    lower_factor: float = 0.8
    min_stiffness_fraction: float = 0.01
    """Tuning never goes below this fraction of the class default stiffness."""
    free_fraction_min: float = 0.5
    orthogonal_cos_max: float = 0.5
    transient_tolerance: float = 0.05
    """The band is evaluated only over a settled interval: a window over which a free part of the
    grasped mass, driven by this same coupling (gains, update interval, loop delay), would itself
    have a ratio outside ``1 +- transient_tolerance`` is a transient (the hand accelerating or
    braking faster than the coupling can follow), and its ratio says nothing about the stiffness:
    "not_evaluated". See :class:`_Follower`."""
    default_max_force_n: float = math.inf
    loop_delay_s: float = 0.0
    """Transport delay of the loop (age of the part state the wrench is computed from, plus
    message latency), seconds; 0 for a loop that runs in step with the physics. When set, the
    clamp also keeps ``C <= 0.25 m / tau^2`` and ``D <= 0.7 m / tau`` with tau = the update
    interval plus this delay (see DELAY_STIFFNESS_FACTOR)."""
    spring_in_physics: bool = False
    """The physics evaluates the spring at every step of ``timestep_s`` against its own newest
    state (virdas_ros/core/coupling.py): the clamp then covers that step only (no update interval,
    no loop delay) and the follower steps the same way."""
    geometric: bool = False
    """Geometric mode: the spring is measured from the part's pose at the grasp, with the part at
    rest, so ``F = Cf P0`` exactly and the physics moves the part by ``F / Cf = P0``. Made by
    :meth:`geometric_mode`, which also turns damping, tuning and the clamp off (no dynamics)."""

    def geometric_mode(self) -> StiffnessConfig:
        """This configuration for geometric mode: no damping, no tuning, no clamp, the spring from the grasp pose."""
        return replace(self, geometric=True, damping_ratio=0.0, tuning_enabled=False, clamp_enabled=False)

    def __post_init__(self) -> None:
        for name in ("timestep_s", "window_s", "min_commanded_translation_m", "min_commanded_rotation_rad",
                     "settle_time_s", "raise_factor", "lower_factor", "min_stiffness_fraction", "transient_tolerance"):
            as_positive(getattr(self, name), name)
        if not (self.default_max_force_n > 0.0):
            raise InputError(f"default_max_force_n must be > 0 (inf = no limit), got {self.default_max_force_n!r}")
        if not (math.isfinite(self.loop_delay_s) and self.loop_delay_s >= 0.0):
            raise InputError(f"loop_delay_s must be >= 0, got {self.loop_delay_s!r}")
        if not (0.0 <= self.damping_ratio < 10.0):
            raise InputError(f"damping_ratio must be in [0, 10), got {self.damping_ratio!r}")
        if not (0.0 < self.band_low < 1.0 < self.band_high):
            raise InputError(f"band must satisfy 0 < band_low < 1 < band_high, got ({self.band_low}, {self.band_high})")
        if not (self.raise_factor > 1.0 > self.lower_factor):
            raise InputError(f"need raise_factor > 1 > lower_factor, got {self.raise_factor}, {self.lower_factor}")


class _Event:
    """A core event: its text for a log line and an event message, and its number (the field VALUE names)."""

    VALUE: ClassVar[str]

    @property
    def value(self) -> float:
        return float(getattr(self, self.VALUE))


@dataclass(frozen=True)
class HardToAssemble(_Event):
    """The spring force exceeded the part's maximum assembly force (raised once per exceedance)."""

    part_name: str
    t_s: float
    force_world_n: np.ndarray
    force_norm_n: float
    max_force_n: float
    part2world: Pose

    VALUE: ClassVar[str] = "force_norm_n"  # the event's number: the spring force [N]

    def text(self) -> str:
        return (f"{self.part_name!r} is hard to assemble: spring force {self.force_norm_n:.3g} N exceeds "
                f"the maximum assembly force {self.max_force_n:.3g} N")


@dataclass(frozen=True)
class WrongDirection(_Event):
    """The part is blocked along the commanded direction: the user should change how the force is applied."""

    part_name: str
    t_s: float
    spring: SpringKind
    commanded_direction_world: np.ndarray
    free_fraction: float
    ratio: float

    VALUE: ClassVar[str] = "ratio"  # the event's number: the displacement ratio beta / alpha

    def text(self) -> str:
        return (f"{self.part_name!r} is blocked along the commanded {self.spring} direction "
                f"{np.round(self.commanded_direction_world, 3).tolist()} (free fraction {self.free_fraction:.2f}): "
                "change how the force is applied")


@dataclass(frozen=True)
class ExperienceUpdated(_Event):
    """A stiffness stayed in the band long enough and went into the history and the experience table."""

    part_name: str
    t_s: float
    spring: SpringKind
    constrained: bool
    stiffness: float
    row: ExperienceRow

    VALUE: ClassVar[str] = "stiffness"  # the event's number: the stiffness committed

    def text(self) -> str:
        return (f"experience updated: {self.part_name!r} {self.spring} stiffness "
                f"{self.stiffness:.4g} ({'constrained' if self.constrained else 'free'} space)")


StiffnessEvent = HardToAssemble | WrongDirection | ExperienceUpdated


@dataclass(frozen=True)
class StiffnessState:
    """What the controller did at one update (published by the node as the stiffness state)."""

    part_name: str
    t_s: float
    constrained: bool
    timestep_s: float
    force_stiffness_n_per_m: float
    force_stiffness_used_n_per_m: float
    force_damping_n_s_per_m: float
    force_clamp_active: bool
    force_band: BandStatus
    force_ratio: float
    commanded_translation_m: float
    force_in_band_time_s: float
    force_at_limit: bool
    force_source: SelectionSource
    torque_stiffness_nm_per_rad: float
    torque_stiffness_used_nm_per_rad: float
    torque_damping_nm_s_per_rad: float
    torque_clamp_active: bool
    torque_band: BandStatus
    torque_ratio: float
    commanded_rotation_rad: float
    torque_in_band_time_s: float
    torque_at_limit: bool
    torque_source: SelectionSource
    elongation_world_m: np.ndarray
    twist_error_world_rad: np.ndarray
    force_expected_ratio: float = math.nan
    """Ratio a free part following under the same coupling would have over the window (see
    :func:`settled_evaluation`); NaN before the first update."""
    torque_expected_ratio: float = math.nan
    hard_to_assemble: bool = False
    """The spring force is above the part's maximum assembly force (the HardToAssemble event's state)."""
    commanded_displacement_m: float = 0.0
    """How far the hand has moved since the grasp, ``|P0|`` [m]."""
    mass_class: int = 0
    """The part's mass class in the experience table."""


@dataclass(frozen=True)
class WrenchCommand:
    """Output of :meth:`StiffnessController.update`: wrench on the part's centre of mass, world frame."""

    force_world_n: np.ndarray
    torque_world_nm: np.ndarray
    state: StiffnessState
    events: tuple[StiffnessEvent, ...]
    target_position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """The part's COM target ``x0 + P0`` [m, world] and orientation (xyzw), the spring's other end."""
    target_quat_xyzw: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    hand_velocity_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hand_angular_velocity_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class _SpringTuning:
    """Per-grasp state of one spring (force or torque)."""

    current: dict[bool, float]
    source: dict[bool, SelectionSource]
    last_committed: dict[bool, float] = field(default_factory=lambda: {False: 0.0, True: 0.0})
    in_band_time_s: float = 0.0
    cooldown_until_s: float = -math.inf
    wrong_direction_active: bool = False
    at_limit: bool = False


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

    def step_in_physics(self, time_s: float, dt_s: float, mass_kg: float, inertia_kgm2: float, timestep_s: float,
                        target_position_m: np.ndarray, target_rotation: Rotation, hand_velocity: np.ndarray,
                        hand_angular_velocity: np.ndarray, force_gains: CouplingGains,
                        torque_gains: CouplingGains) -> _FollowerState:
        """Advance to ``time_s`` as the physics does: the previous update's spring, its target moved on with
        that update's hand velocity, evaluated at every step of ``timestep_s`` (semi-implicit Euler); then
        keep this update's spring for the next interval."""
        if self.states and self.spring is not None:
            last = self.states[-1]
            position, velocity = last.position_m.copy(), last.velocity_m_per_s.copy()
            rotation, angular_velocity = last.rotation, last.angular_velocity_rad_per_s.copy()
            target_m, target_rot, hand_v, hand_w, gains_f, gains_t = self.spring
            steps = max(1, min(1000, int(round(dt_s / timestep_s))))
            h = dt_s / steps
            # the target's turn over one step, applied step after step
            turn = Rotation.from_rotvec(h * hand_w)
            for k in range(steps):
                elapsed = k * h
                force = gains_f.stiffness * (target_m + elapsed * hand_v - position) + gains_f.damping * (hand_v - velocity)
                torque = (gains_t.stiffness * (target_rot * rotation.inv()).as_rotvec()
                          + gains_t.damping * (hand_w - angular_velocity))
                velocity = velocity + h * force / mass_kg
                position = position + h * velocity
                angular_velocity = angular_velocity + h * torque / inertia_kgm2
                rotation = Rotation.from_rotvec(h * angular_velocity) * rotation
                target_rot = turn * target_rot
            state = _FollowerState(time_s, position, velocity, rotation, angular_velocity)
            finite = math.isfinite(float(position.sum() + velocity.sum() + angular_velocity.sum()))
            if not finite or float(np.linalg.norm(position - target_position_m)) > 1e3:
                self.states.clear()
            else:
                self.states = deque([state])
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

    def step(self, time_s: float, dt_s: float, mass_kg: float, inertia_kgm2: float, target_position_m: np.ndarray,
             target_rotation: Rotation, hand_velocity: np.ndarray, hand_angular_velocity: np.ndarray,
             force_gains: CouplingGains, torque_gains: CouplingGains, delay_s: float) -> _FollowerState:
        """Advance to ``time_s`` under the wrench held since the last update, then compute the next one."""
        if self.states:
            last = self.states[-1]
            velocity = last.velocity_m_per_s + dt_s * self.force_n / mass_kg
            position = last.position_m + dt_s * last.velocity_m_per_s + 0.5 * dt_s**2 * self.force_n / mass_kg
            angular_velocity = last.angular_velocity_rad_per_s + dt_s * self.torque_nm / inertia_kgm2
            rotation = Rotation.from_rotvec(0.5 * dt_s * (last.angular_velocity_rad_per_s + angular_velocity)) * last.rotation
            state = _FollowerState(time_s, position, velocity, rotation, angular_velocity)
            # one sum: any NaN or inf (or an overflow, far off anyway) makes it non-finite
            finite = math.isfinite(float(position.sum() + velocity.sum() + angular_velocity.sum()))
            # far off (an unclamped coupling may diverge, as the part would): start again, following
            if not finite or float(np.linalg.norm(position - target_position_m)) > 1e3:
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


@dataclass
class _Grasp:
    part_name: str
    mass_kg: float
    inertia_min_kgm2: float
    max_force_n: float
    hand_at_grasp: Pose
    part_at_grasp: Pose
    constrained: bool
    t_last_s: float
    hand_last: Pose
    force: _SpringTuning
    torque: _SpringTuning
    window: deque[_Sample]
    follower: _Follower = field(default_factory=_Follower)
    over_max_force: bool = False
    # (hand at the grasp)^-1 and (part at the grasp) as Rotations, used by every update
    hand_at_grasp_inverse: Rotation = field(init=False)
    part_at_grasp_rotation: Rotation = field(init=False)

    def __post_init__(self) -> None:
        self.hand_at_grasp_inverse = self.hand_at_grasp.rotation().inv()
        self.part_at_grasp_rotation = self.part_at_grasp.rotation()


# -- the controller -------------------------------------------------------------------------


class StiffnessController:
    """Turns the hand's displacement since the grasp into a wrench on the grasped part.

    The target of the part is its grasp pose moved by the hand's displacement since the
    grasp: position ``x0 + P0`` (``P0`` the hand's translation, world frame) and orientation
    ``(hand_now * hand_at_grasp^-1) * part_at_grasp``. The zero-length spring between the
    part's centre of mass and that target gives ``F = Cf * (x0 + P0 - x)``, which is the
    paper's ``F = Cf * P0`` whenever the part is where it was grasped (at t0, or held fixed);
    likewise ``tau = Cs * theta * k`` for the rotation from the part to its target. A damper
    on the velocity of the target relative to the part (hand velocity by finite difference)
    adds stability. One part is grasped at a time.
    """

    def __init__(self, table: ExperienceTable | None = None, config: StiffnessConfig | None = None) -> None:
        self.table = table if table is not None else ExperienceTable()
        self.config = config if config is not None else StiffnessConfig()
        self._histories: dict[str, PartHistory] = {}
        self._grasp: _Grasp | None = None

    # -- history -----------------------------------------------------------------------

    def history(self, part_name: str) -> PartHistory:
        """The history stiffnesses of a part seen in this scene; StiffnessError for an unknown part."""
        try:
            return self._histories[part_name]
        except KeyError:
            known = sorted(self._histories)
            raise StiffnessError(f"unknown part {part_name!r}: no history stiffness (known parts: {known})") from None

    def set_history(self, part_name: str, history: PartHistory) -> None:
        """Set a part's history stiffnesses (e.g. restored from a saved scene); values must be >= 0."""
        for name in ("h1_n_per_m", "h2_n_per_m", "hs1_nm_per_rad", "hs2_nm_per_rad"):
            value = getattr(history, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0.0:
                raise InputError(f"history {name} of part {part_name!r} must be finite and >= 0, got {value!r}")
        self._histories[part_name] = history

    @property
    def grasped_part(self) -> str | None:
        """Name of the grasped part, or None."""
        return self._grasp.part_name if self._grasp is not None else None

    @property
    def part_at_grasp(self) -> Pose | None:
        """The grasped part's centre-of-mass pose at the grasp (the spring's anchor), or None."""
        return self._grasp.part_at_grasp if self._grasp is not None else None

    # -- grasp / release ---------------------------------------------------------------

    def grasp(
        self,
        part_name: str,
        mass_kg: float,
        inertia_kgm2: object,
        part2world: Pose | tuple[object, object],
        hand2world: Pose | tuple[object, object],
        constrained: bool,
        t_s: float,
        max_force_n: float | None = None,
    ) -> StiffnessState:
        """Start a grasp at time ``t_s`` (s): select the stiffnesses by the paper's rule and anchor the spring.

        ``inertia_kgm2``: scalar, (3,) principal moments or (3, 3) tensor, kg m^2.
        ``max_force_n``: the designer's maximum assembly force (default from the config).
        Re-grasping while a part is held releases it first.
        """
        if not isinstance(part_name, str) or not part_name:
            raise InputError(f"part_name must be a non-empty string, got {part_name!r}")
        mass = as_positive(mass_kg, "mass_kg")
        inertia_min = smallest_principal_inertia_kgm2(inertia_kgm2)
        part_pose = as_pose(part2world, "part2world")
        hand_pose = as_pose(hand2world, "hand2world")
        time_s = float(t_s)
        if not math.isfinite(time_s):
            raise InputError(f"t_s must be finite, got {t_s!r}")
        max_force = self.config.default_max_force_n if max_force_n is None else as_positive(max_force_n, "max_force_n")
        if self._grasp is not None:
            self.release()
        history = self._histories.setdefault(part_name, PartHistory())
        grasp = _Grasp(
            part_name=part_name,
            mass_kg=mass,
            inertia_min_kgm2=inertia_min,
            max_force_n=max_force,
            hand_at_grasp=hand_pose,
            part_at_grasp=part_pose,
            constrained=bool(constrained),
            t_last_s=time_s,
            hand_last=hand_pose,
            force=_SpringTuning(current={False: 0.0, True: 0.0}, source={False: "table", True: "table"}),
            torque=_SpringTuning(current={False: 0.0, True: 0.0}, source={False: "table", True: "table"}),
            window=deque([_Sample(time_s, hand_pose.position_m, part_pose.position_m, hand_pose.quat_xyzw,
                                  part_pose.quat_xyzw, part_pose.position_m, part_pose.quat_xyzw)]),
        )
        self._enter_space(grasp, history, bool(constrained))
        self._grasp = grasp
        zero = np.zeros(3)
        return self._state(grasp, time_s, self.config.timestep_s,
                           self._coupling(grasp.force.current[grasp.constrained], mass, self.config.timestep_s),
                           self._coupling(grasp.torque.current[grasp.constrained], inertia_min, self.config.timestep_s),
                           None, None, zero, zero, hand_pose)

    def release(self) -> PartHistory | None:
        """End the grasp; returns the released part's history stiffnesses (None if nothing was held)."""
        grasp, self._grasp = self._grasp, None
        return self._histories[grasp.part_name] if grasp is not None else None

    def _enter_space(self, grasp: _Grasp, history: PartHistory, constrained: bool) -> None:
        """Apply the selection rule the first time the grasped part is in a space during this grasp."""
        grasp.constrained = constrained
        if grasp.force.current[constrained] == 0.0:
            same, other = (history.h2_n_per_m, history.h1_n_per_m) if constrained else (history.h1_n_per_m, history.h2_n_per_m)
            selection = select_stiffness(same, other, self.table.force_stiffness_n_per_m(grasp.mass_kg, constrained))
            grasp.force.current[constrained] = selection.stiffness
            grasp.force.source[constrained] = selection.source
            if constrained:
                history.h2_n_per_m = selection.history_same
            else:
                history.h1_n_per_m = selection.history_same
        if grasp.torque.current[constrained] == 0.0:
            same, other = ((history.hs2_nm_per_rad, history.hs1_nm_per_rad) if constrained
                           else (history.hs1_nm_per_rad, history.hs2_nm_per_rad))
            selection = select_stiffness(same, other, self.table.torque_stiffness_nm_per_rad(grasp.mass_kg, constrained))
            grasp.torque.current[constrained] = selection.stiffness
            grasp.torque.source[constrained] = selection.source
            if constrained:
                history.hs2_nm_per_rad = selection.history_same
            else:
                history.hs1_nm_per_rad = selection.history_same
        for tuning in (grasp.force, grasp.torque):
            tuning.in_band_time_s = 0.0
            tuning.cooldown_until_s = -math.inf
            tuning.wrong_direction_active = False
            tuning.at_limit = False

    # -- update ------------------------------------------------------------------------

    def update(
        self,
        t_s: float,
        hand2world: Pose | tuple[object, object],
        part2world: Pose | tuple[object, object],
        part_twist: object,
        constrained: bool,
        free_motion: FreeMotion | None = None,
        part_name: str | None = None,
        loop_delay_s: float | None = None,
        tuning_paused: bool = False,
    ) -> WrenchCommand:
        """One control step at time ``t_s`` (s, strictly increasing).

        ``part_twist`` (6,): the part's angular (rad/s) then linear (m/s) velocity, world frame (geometry.TWIST_ORDER).
        ``constrained``: the part is held by joints or contacts. ``free_motion``: optional
        free-motion bases from the joint (to tell "wrong direction" from "too soft").
        ``part_name``: if given, must be the grasped part. ``loop_delay_s``: the loop delay
        measured now, kept in ``config.loop_delay_s`` for the clamp from this update on (None:
        unchanged). ``tuning_paused``: no tuning at this update (the part is not being simulated,
        so a frozen part would read as one too stiff or too soft). In geometric mode the spring is
        measured from the part's pose at the grasp with the part at rest, whatever ``part2world``
        and ``part_twist`` say. Raises StiffnessError without a grasp and InputError for bad data;
        no force is ever computed from bad data.
        """
        grasp = self._grasp
        if grasp is None:
            raise StiffnessError("update() called with no part grasped; call grasp() first")
        if part_name is not None and part_name != grasp.part_name:
            raise StiffnessError(f"update() for part {part_name!r} but the grasped part is {grasp.part_name!r}")
        time_s = float(t_s)
        if not math.isfinite(time_s) or time_s <= grasp.t_last_s:
            raise InputError(f"t_s must be finite and > the previous time {grasp.t_last_s!r}, got {t_s!r}")
        hand = as_pose(hand2world, "hand2world")
        part = as_pose(part2world, "part2world")
        twist = as_twist(part_twist, "part_twist")
        translation_basis = rotation_basis = None
        if free_motion is not None:
            if free_motion.translation_basis_world is not None:
                translation_basis = _check_basis(free_motion.translation_basis_world, "free_motion.translation_basis_world")
            if free_motion.rotation_basis_world is not None:
                rotation_basis = _check_basis(free_motion.rotation_basis_world, "free_motion.rotation_basis_world")

        if loop_delay_s is not None and loop_delay_s != self.config.loop_delay_s:
            self.config = replace(self.config, loop_delay_s=float(loop_delay_s))
        config = self.config
        if config.geometric:
            part, twist = grasp.part_at_grasp, np.zeros(6)
        history = self._histories[grasp.part_name]
        if bool(constrained) != grasp.constrained:
            self._enter_space(grasp, history, bool(constrained))
            grasp.window = deque([grasp.window[-1]])
        space = grasp.constrained
        dt_s = time_s - grasp.t_last_s
        # Evaluated in the physics, the spring acts over one physics step whatever the update interval.
        timestep_s = config.timestep_s if config.spring_in_physics else max(config.timestep_s, dt_s)

        # displacement of the hand since the grasp, and the part's target
        hand_translation_m = hand.position_m - grasp.hand_at_grasp.position_m
        hand_rotation = hand.rotation() * grasp.hand_at_grasp_inverse
        target_position_m = grasp.part_at_grasp.position_m + hand_translation_m
        target_rotation = hand_rotation * grasp.part_at_grasp_rotation
        elongation_world_m = target_position_m - part.position_m
        twist_error_world_rad = (target_rotation * part.rotation().inv()).as_rotvec()
        hand_velocity = (hand.position_m - grasp.hand_last.position_m) / dt_s
        hand_angular_velocity = rotation_displacement_rotvec(hand.quat_xyzw, grasp.hand_last.quat_xyzw) / dt_s

        force_gains = self._coupling(grasp.force.current[space], grasp.mass_kg, timestep_s)
        torque_gains = self._coupling(grasp.torque.current[space], grasp.inertia_min_kgm2, timestep_s)
        with np.errstate(over="ignore", invalid="ignore"):
            spring_force = spring_force_n(force_gains.stiffness, elongation_world_m)
            force_world_n = spring_force + force_gains.damping * (hand_velocity - twist[3:])
            torque_world_nm = (torsion_torque_nm(torque_gains.stiffness, twist_error_world_rad)
                               + torque_gains.damping * (hand_angular_velocity - twist[:3]))
        if not (np.all(np.isfinite(force_world_n)) and np.all(np.isfinite(torque_world_nm))):
            raise StiffnessError(f"non-finite wrench for part {grasp.part_name!r} (elongation "
                                 f"{elongation_world_m.tolist()} m, stiffness {force_gains.stiffness:g} N/m): "
                                 "the coupling has diverged")

        events: list[StiffnessEvent] = []
        spring_norm = float(np.linalg.norm(spring_force))
        if spring_norm > grasp.max_force_n:
            if not grasp.over_max_force:
                events.append(HardToAssemble(grasp.part_name, time_s, spring_force, spring_norm, grasp.max_force_n, part))
            grasp.over_max_force = True
        else:
            grasp.over_max_force = False

        # what a free part would do under this coupling, seen as late as the part is seen
        if config.spring_in_physics:
            followed = grasp.follower.step_in_physics(time_s, dt_s, grasp.mass_kg, grasp.inertia_min_kgm2,
                                                      config.timestep_s, target_position_m, target_rotation,
                                                      hand_velocity, hand_angular_velocity, force_gains, torque_gains)
        else:
            followed = grasp.follower.step(time_s, dt_s, grasp.mass_kg, grasp.inertia_min_kgm2, target_position_m,
                                           target_rotation, hand_velocity, hand_angular_velocity, force_gains,
                                           torque_gains, config.loop_delay_s)
        follower_quat = followed.rotation.as_quat()

        # sliding window: the reference sample is the newest one at least window_s old
        grasp.window.append(_Sample(time_s, hand.position_m, part.position_m, hand.quat_xyzw, part.quat_xyzw,
                                    followed.position_m, follower_quat))
        while len(grasp.window) > 2 and grasp.window[1].t_s <= time_s - config.window_s:
            grasp.window.popleft()
        reference = grasp.window[0]
        band = (config.band_low, config.band_high)
        force_eval = settled_evaluation(
            evaluate_band(hand.position_m - reference.hand_position_m, part.position_m - reference.part_position_m,
                          config.min_commanded_translation_m, translation_basis, band,
                          config.free_fraction_min, config.orthogonal_cos_max),
            followed.position_m - reference.follower_position_m, config.transient_tolerance)
        hand_turn, part_turn, follower_turn = rotation_displacement_rotvec(
            np.stack([hand.quat_xyzw, part.quat_xyzw, follower_quat]),
            np.stack([reference.hand_quat_xyzw, reference.part_quat_xyzw, reference.follower_quat_xyzw]))
        torque_eval = settled_evaluation(
            evaluate_band(hand_turn, part_turn, config.min_commanded_rotation_rad, rotation_basis, band,
                          config.free_fraction_min, config.orthogonal_cos_max),
            follower_turn, config.transient_tolerance)
        if config.tuning_enabled and not tuning_paused:
            events.extend(self._tune(grasp, history, "force", force_eval, time_s, dt_s,
                                     self._stiffness_limit(grasp.mass_kg, timestep_s)))
            events.extend(self._tune(grasp, history, "torque", torque_eval, time_s, dt_s,
                                     self._stiffness_limit(grasp.inertia_min_kgm2, timestep_s)))

        grasp.t_last_s = time_s
        grasp.hand_last = hand
        state = self._state(grasp, time_s, timestep_s, force_gains, torque_gains, force_eval, torque_eval,
                            elongation_world_m, twist_error_world_rad, hand)
        return WrenchCommand(force_world_n, torque_world_nm, state, tuple(events), target_position_m,
                             target_rotation.as_quat(), hand_velocity, hand_angular_velocity)

    def _stiffness_limit(self, inertia: float, timestep_s: float) -> float:
        """The largest stiffness the clamp lets through (inf when the clamp is off)."""
        if not self.config.clamp_enabled:
            return math.inf
        limit = stiffness_limit(inertia, timestep_s)
        if self.config.loop_delay_s > 0.0 and not self.config.spring_in_physics:
            limit = min(limit, stiffness_limit(inertia, timestep_s + self.config.loop_delay_s, DELAY_STIFFNESS_FACTOR))
        return limit

    def _coupling(self, stiffness: float, inertia: float, timestep_s: float) -> CouplingGains:
        """The stability clamp for the step h and, with a loop delay, for tau = h + delay."""
        config = self.config
        gains = clamp_coupling(stiffness, config.damping_ratio, inertia, timestep_s, config.clamp_enabled)
        # The delay clamp is for a wrench computed from a stale state and held; a spring evaluated
        # in the physics sees the newest state at every step, so only the step bound applies.
        if config.clamp_enabled and config.loop_delay_s > 0.0 and not config.spring_in_physics:
            delayed = clamp_coupling(gains.stiffness, config.damping_ratio, inertia, timestep_s + config.loop_delay_s,
                                     True, DELAY_STIFFNESS_FACTOR, DELAY_DAMPING_FACTOR)
            gains = CouplingGains(delayed.stiffness, min(gains.damping, delayed.damping),
                                  gains.stiffness_clamped or delayed.stiffness_clamped,
                                  gains.damping_clamped or delayed.damping_clamped)
        return gains

    def _tune(self, grasp: _Grasp, history: PartHistory, kind: SpringKind, evaluation: BandEvaluation,
              time_s: float, dt_s: float, limit: float) -> list[StiffnessEvent]:
        """Apply the band rule to one spring; commit a stiffness that stayed in the band for settle_time_s."""
        config = self.config
        tuning = grasp.force if kind == "force" else grasp.torque
        space = grasp.constrained
        events: list[StiffnessEvent] = []
        status = evaluation.status
        if status != "wrong_direction":
            tuning.wrong_direction_active = False
        if status == "not_evaluated":
            return events
        if status == "in":
            tuning.in_band_time_s += dt_s
            stiffness = tuning.current[space]
            if tuning.in_band_time_s >= config.settle_time_s and stiffness != tuning.last_committed[space]:
                tuning.last_committed[space] = stiffness
                events.append(self._commit(grasp, history, kind, stiffness, time_s))
            return events
        tuning.in_band_time_s = 0.0
        if status == "wrong_direction":
            if not tuning.wrong_direction_active:
                events.append(WrongDirection(grasp.part_name, time_s, kind, evaluation.direction,
                                             evaluation.free_fraction, evaluation.ratio))
            tuning.wrong_direction_active = True
            return events
        if time_s < tuning.cooldown_until_s:
            return events
        stiffness = tuning.current[space]
        if status == "below":
            raised = min(stiffness * config.raise_factor, limit)
            tuning.at_limit = raised <= stiffness
            if raised > stiffness:
                tuning.current[space] = raised
                tuning.cooldown_until_s = time_s + config.window_s
        else:  # above
            tuning.at_limit = False
            if stiffness > limit:
                # The clamp, not the tuning, sets the stiffness now: what the part feels is the
                # limit of the loop delay measured at this update. Lowering from that limit would
                # write a momentary delay estimate (a stall, a burst of stale part states) into
                # the tuned stiffness and from there into the history and the table, and ratchet
                # it down spike after spike; the clamp lifts again by itself when the delay falls.
                return events
            row = self.table.scheme.default_row(self.table.scheme.class_index(grasp.mass_kg))
            default = {("force", False): row.c1_n_per_m, ("force", True): row.c2_n_per_m,
                       ("torque", False): row.cs1_nm_per_rad, ("torque", True): row.cs2_nm_per_rad}[(kind, space)]
            lowered = max(stiffness * config.lower_factor, config.min_stiffness_fraction * default)
            if lowered < stiffness:
                tuning.current[space] = lowered
                tuning.cooldown_until_s = time_s + config.window_s
        return events

    def _commit(self, grasp: _Grasp, history: PartHistory, kind: SpringKind, stiffness: float,
                time_s: float) -> ExperienceUpdated:
        """Write a settled stiffness into the part's history and, with the other space's value, into the table.

        The paper updates the record with the part's current pair (C1_r, C2_r) at once. The
        settled space contributes ``stiffness``; the other space contributes the stiffness
        used for it during this grasp, or else the part's history value for it, and 0
        (none: column skipped, see :meth:`ExperienceTable.record_force`) if it has neither.
        """
        tuning = grasp.force if kind == "force" else grasp.torque
        space = grasp.constrained
        if kind == "force":
            if space:
                history.h2_n_per_m = stiffness
            else:
                history.h1_n_per_m = stiffness
            other_history = history.h1_n_per_m if space else history.h2_n_per_m
        else:
            if space:
                history.hs2_nm_per_rad = stiffness
            else:
                history.hs1_nm_per_rad = stiffness
            other_history = history.hs1_nm_per_rad if space else history.hs2_nm_per_rad
        other = tuning.current[not space] or other_history
        free_value, constrained_value = (other, stiffness) if space else (stiffness, other)
        if kind == "force":
            row = self.table.record_force(grasp.mass_kg, free_value, constrained_value)
        else:
            row = self.table.record_torque(grasp.mass_kg, free_value, constrained_value)
        return ExperienceUpdated(grasp.part_name, time_s, kind, space, stiffness, row)

    def _state(self, grasp: _Grasp, time_s: float, timestep_s: float, force_gains: CouplingGains,
               torque_gains: CouplingGains, force_eval: BandEvaluation | None, torque_eval: BandEvaluation | None,
               elongation_world_m: np.ndarray, twist_error_world_rad: np.ndarray, hand: Pose) -> StiffnessState:
        space = grasp.constrained
        return StiffnessState(
            part_name=grasp.part_name,
            t_s=time_s,
            constrained=space,
            timestep_s=timestep_s,
            force_stiffness_n_per_m=grasp.force.current[space],
            force_stiffness_used_n_per_m=force_gains.stiffness,
            force_damping_n_s_per_m=force_gains.damping,
            force_clamp_active=force_gains.clamp_active,
            force_band=force_eval.status if force_eval else "not_evaluated",
            force_ratio=force_eval.ratio if force_eval else math.nan,
            commanded_translation_m=force_eval.alpha if force_eval else 0.0,
            force_in_band_time_s=grasp.force.in_band_time_s,
            force_at_limit=grasp.force.at_limit,
            force_source=grasp.force.source[space],
            torque_stiffness_nm_per_rad=grasp.torque.current[space],
            torque_stiffness_used_nm_per_rad=torque_gains.stiffness,
            torque_damping_nm_s_per_rad=torque_gains.damping,
            torque_clamp_active=torque_gains.clamp_active,
            torque_band=torque_eval.status if torque_eval else "not_evaluated",
            torque_ratio=torque_eval.ratio if torque_eval else math.nan,
            commanded_rotation_rad=torque_eval.alpha if torque_eval else 0.0,
            torque_in_band_time_s=grasp.torque.in_band_time_s,
            torque_at_limit=grasp.torque.at_limit,
            torque_source=grasp.torque.source[space],
            elongation_world_m=elongation_world_m,
            twist_error_world_rad=twist_error_world_rad,
            force_expected_ratio=force_eval.expected_ratio if force_eval else math.nan,
            torque_expected_ratio=torque_eval.expected_ratio if torque_eval else math.nan,
            hard_to_assemble=grasp.over_max_force,
            commanded_displacement_m=float(np.linalg.norm(hand.position_m - grasp.hand_at_grasp.position_m)),
            mass_class=int(self.table.scheme.class_index(grasp.mass_kg)),
        )
