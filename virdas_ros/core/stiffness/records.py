"""The controller's configuration, its events and the records it returns (state, wrench command)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.experience import ExperienceRow
from virdas_ros.core.geometry import Pose
from virdas_ros.core.stiffness.law import BandStatus, SelectionSource, SpringKind, as_positive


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
class SpringState:
    """What one spring, the translational (force) or the torsion (torque) one, did at one update.

    The same record serves both springs, so its fields carry no unit: SI, the force spring's
    then the torsion spring's, stiffness N/m | N m/rad, damping N s/m | N m s/rad, commanded
    displacement m | rad.
    """

    stiffness: float
    """The tuned stiffness of the space the part is in (before the stability clamp)."""
    stiffness_used: float
    """The stiffness the spring acts with: :attr:`stiffness` after the stability clamp."""
    damping: float
    clamp_active: bool
    band: BandStatus
    ratio: float
    """beta / alpha over the window; NaN if not evaluated."""
    commanded: float
    """alpha, the commanded displacement over the window (0 before the first update)."""
    in_band_time_s: float
    at_limit: bool
    """The last raise was capped at the stability limit."""
    source: SelectionSource
    expected_ratio: float = math.nan
    """Ratio a free part following under the same coupling would have over the window (see
    :func:`settled_evaluation`); NaN before the first update."""


@dataclass(frozen=True)
class StiffnessState:
    """What the controller did at one update (published by the node as the stiffness state)."""

    part_name: str
    t_s: float
    constrained: bool
    timestep_s: float
    force: SpringState
    """The translational spring (N/m, N s/m, m)."""
    torque: SpringState
    """The torsion spring (N m/rad, N m s/rad, rad)."""
    elongation_world_m: np.ndarray
    twist_error_world_rad: np.ndarray
    hard_to_assemble: bool = False
    """The spring force is above the part's maximum assembly force (the HardToAssemble event's state)."""
    commanded_displacement_m: float = 0.0
    """How far the hand has moved since the grasp, ``|P0|`` [m]."""
    mass_class: int = 0
    """The part's mass class in the experience table."""


@dataclass(frozen=True)
class SpringCommand:
    """The coupling spring of one update, for a physics that evaluates it at every step (scene frame): the part's
    COM target [m] and orientation (xyzw), the gains used (after the clamp) and the hand's velocities."""

    target_position_m: np.ndarray
    target_quat_xyzw: np.ndarray
    force_stiffness_n_per_m: float
    force_damping_n_s_per_m: float
    torque_stiffness_nm_per_rad: float
    torque_damping_nm_s_per_rad: float
    hand_velocity_m_s: np.ndarray
    hand_angular_velocity_rad_s: np.ndarray

    def same_as(self, other: SpringCommand) -> bool:
        """Every field equal, bit for bit (the same spring computed twice)."""
        return (self.force_stiffness_n_per_m == other.force_stiffness_n_per_m
                and self.force_damping_n_s_per_m == other.force_damping_n_s_per_m
                and self.torque_stiffness_nm_per_rad == other.torque_stiffness_nm_per_rad
                and self.torque_damping_nm_s_per_rad == other.torque_damping_nm_s_per_rad
                and all(np.array_equal(a, b) for a, b in (
                    (self.target_position_m, other.target_position_m), (self.target_quat_xyzw, other.target_quat_xyzw),
                    (self.hand_velocity_m_s, other.hand_velocity_m_s),
                    (self.hand_angular_velocity_rad_s, other.hand_angular_velocity_rad_s))))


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
