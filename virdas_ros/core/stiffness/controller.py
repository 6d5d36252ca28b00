"""The stiffness controller: grasp, update (spring, tuning, events) and release of the held part."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError, StiffnessError
from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.geometry import Pose, as_pose, as_twist
from virdas_ros.core.stiffness.law import (
    BandStatus, CouplingGains, DELAY_DAMPING_FACTOR, DELAY_STIFFNESS_FACTOR, SelectionSource, SpringKind, as_positive,
    clamp_coupling, rotation_displacement_rotvec, smallest_principal_inertia_kg_m2, spring_force_n,
    stiffness_limit, torsion_torque_nm,
)
from virdas_ros.core.stiffness.selection import PartHistory, select_stiffness
from virdas_ros.core.stiffness.band import BandEvaluation, FreeMotion, _check_basis, evaluate_band, settled_evaluation
from virdas_ros.core.stiffness.records import (
    ExperienceUpdated, HardToAssemble, SpringState, StiffnessConfig, StiffnessEvent, StiffnessState,
    SpringCommand, WrenchCommand, WrongDirection,
)
from virdas_ros.core.stiffness import follower_kernel
from virdas_ros.core.stiffness.follower import _Follower, _Sample

SPRING_KINDS: tuple[SpringKind, ...] = ("force", "torque")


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

    def state(self, constrained: bool, gains: CouplingGains, evaluation: BandEvaluation | None) -> SpringState:
        """This spring's record at an update: its stiffness in the space, the clamped gains, the band
        evaluation (None: not evaluated yet, at the grasp)."""
        band: BandStatus
        if evaluation is None:
            band, ratio, commanded, expected_ratio = "not_evaluated", math.nan, 0.0, math.nan
        else:
            band, ratio, commanded = evaluation.status, evaluation.ratio, evaluation.alpha
            expected_ratio = evaluation.expected_ratio
        return SpringState(
            stiffness=self.current[constrained],
            stiffness_used=gains.stiffness,
            damping=gains.damping,
            clamp_active=gains.clamp_active,
            band=band,
            ratio=ratio,
            commanded=commanded,
            in_band_time_s=self.in_band_time_s,
            at_limit=self.at_limit,
            source=self.source[constrained],
            expected_ratio=expected_ratio,
        )


@dataclass
class _Grasp:
    part_name: str
    mass_kg: float
    inertia_min_kg_m2: float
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

    def spring(self, kind: SpringKind) -> _SpringTuning:
        return self.force if kind == "force" else self.torque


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
        if self.config.spring_in_physics:
            follower_kernel.warm_up()  # once per process: no hand pose waits for numba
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
        inertia_kg_m2: object,
        part2world: Pose | tuple[object, object],
        hand2world: Pose | tuple[object, object],
        constrained: bool,
        t_s: float,
        max_force_n: float | None = None,
    ) -> StiffnessState:
        """Start a grasp at time ``t_s`` (s): select the stiffnesses by the paper's rule and anchor the spring.

        ``inertia_kg_m2``: scalar, (3,) principal moments or (3, 3) tensor, kg m^2.
        ``max_force_n``: the designer's maximum assembly force (default from the config).
        Re-grasping while a part is held releases it first.
        """
        if not isinstance(part_name, str) or not part_name:
            raise InputError(f"part_name must be a non-empty string, got {part_name!r}")
        mass = as_positive(mass_kg, "mass_kg")
        inertia_min = smallest_principal_inertia_kg_m2(inertia_kg_m2)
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
            inertia_min_kg_m2=inertia_min,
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
        for kind in SPRING_KINDS:
            tuning = grasp.spring(kind)
            if tuning.current[constrained] == 0.0:
                selection = select_stiffness(history.stiffness(kind, constrained),
                                             history.stiffness(kind, not constrained),
                                             self._table_stiffness(kind, grasp.mass_kg, constrained))
                tuning.current[constrained] = selection.stiffness
                tuning.source[constrained] = selection.source
                history.set_stiffness(kind, constrained, selection.history_same)
            tuning.in_band_time_s = 0.0
            tuning.cooldown_until_s = -math.inf
            tuning.wrong_direction_active = False
            tuning.at_limit = False

    def _table_stiffness(self, kind: SpringKind, mass_kg: float, constrained: bool) -> float:
        """The experience table's stiffness of one spring for the part's mass class and space."""
        if kind == "force":
            return self.table.force_stiffness_n_per_m(mass_kg, constrained)
        return self.table.torque_stiffness_nm_per_rad(mass_kg, constrained)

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
        on_spring: Callable[[SpringCommand], None] | None = None,
    ) -> WrenchCommand:
        """One control step at time ``t_s`` (s, strictly increasing).

        ``part_twist`` (6,): the part's angular (rad/s) then linear (m/s) velocity, world frame (geometry.TWIST_ORDER).
        ``constrained``: the part is held by joints or contacts. ``free_motion``: optional
        free-motion bases from the joint (to tell "wrong direction" from "too soft").
        ``part_name``: if given, must be the grasped part. ``loop_delay_s``: the loop delay
        measured now, kept in ``config.loop_delay_s`` for the clamp from this update on (None:
        unchanged). ``tuning_paused``: no tuning at this update (the part is not being simulated,
        so a frozen part would read as one too stiff or too soft). ``on_spring``: called with this update's
        spring as soon as it is known, before the band evaluation and the tuning (which act from the next
        update on), so that a caller can send it on at once. In geometric mode the spring is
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
        spring, dt_s, timestep_s, twist_error_world_rad, force_gains, torque_gains = self._spring(
            grasp, hand, time_s, part.quat_xyzw)
        target_position_m, target_quat_xyzw = spring.target_position_m, spring.target_quat_xyzw
        hand_velocity, hand_angular_velocity = spring.hand_velocity_m_s, spring.hand_angular_velocity_rad_s
        elongation_world_m = target_position_m - part.position_m
        with np.errstate(over="ignore", invalid="ignore"):
            spring_force = spring_force_n(force_gains.stiffness, elongation_world_m)
            force_world_n = spring_force + force_gains.damping * (hand_velocity - twist[3:])
            torque_world_nm = (torsion_torque_nm(torque_gains.stiffness, twist_error_world_rad)
                               + torque_gains.damping * (hand_angular_velocity - twist[:3]))
        if not (np.all(np.isfinite(force_world_n)) and np.all(np.isfinite(torque_world_nm))):
            raise StiffnessError(f"non-finite wrench for part {grasp.part_name!r} (elongation "
                                 f"{elongation_world_m.tolist()} m, stiffness {force_gains.stiffness:g} N/m): "
                                 "the coupling has diverged")

        if on_spring is not None:
            on_spring(spring)
        events: list[StiffnessEvent] = []
        spring_norm = float(np.linalg.norm(spring_force))
        if spring_norm > grasp.max_force_n:
            if not grasp.over_max_force:
                events.append(HardToAssemble(grasp.part_name, time_s, spring_force, spring_norm, grasp.max_force_n, part))
            grasp.over_max_force = True
        else:
            grasp.over_max_force = False

        # what a free part would do under this coupling, seen as late as the part is seen
        target_rotation = Rotation.from_quat(target_quat_xyzw)
        if config.spring_in_physics:
            followed = grasp.follower.step_in_physics(time_s, dt_s, grasp.mass_kg, grasp.inertia_min_kg_m2,
                                                      config.timestep_s, target_position_m, target_rotation,
                                                      hand_velocity, hand_angular_velocity, force_gains, torque_gains)
        else:
            followed = grasp.follower.step(time_s, dt_s, grasp.mass_kg, grasp.inertia_min_kg_m2, target_position_m,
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
                                     self._stiffness_limit(grasp.inertia_min_kg_m2, timestep_s)))

        grasp.t_last_s = time_s
        grasp.hand_last = hand
        state = self._state(grasp, time_s, timestep_s, force_gains, torque_gains, force_eval, torque_eval,
                            elongation_world_m, twist_error_world_rad, hand)
        return WrenchCommand(force_world_n, torque_world_nm, state, tuple(events), target_position_m,
                             target_quat_xyzw, hand_velocity, hand_angular_velocity)

    def _stiffness_limit(self, inertia: float, timestep_s: float) -> float:
        """The largest stiffness the clamp lets through (inf when the clamp is off)."""
        if not self.config.clamp_enabled:
            return math.inf
        limit = stiffness_limit(inertia, timestep_s)
        if self.config.loop_delay_s > 0.0 and not self.config.spring_in_physics:
            limit = min(limit, stiffness_limit(inertia, timestep_s + self.config.loop_delay_s, DELAY_STIFFNESS_FACTOR))
        return limit

    def spring_for(self, t_s: float, hand2world: Pose | tuple[object, object]) -> SpringCommand | None:
        """The spring ``update`` at ``t_s`` with this hand pose sends if the part stays in its space (free or
        constrained): it needs no part state, so a caller can send it before reading one. None without a
        grasp, when the spring is not evaluated in the physics, or for a time or pose ``update`` refuses.
        Changes nothing."""
        grasp = self._grasp
        time_s = float(t_s)
        if grasp is None or not self.config.spring_in_physics or not (math.isfinite(time_s) and time_s > grasp.t_last_s):
            return None
        try:
            hand = as_pose(hand2world, "hand2world")
        except InputError:
            return None
        return self._spring(grasp, hand, time_s, grasp.part_at_grasp.quat_xyzw)[0]

    def _spring(self, grasp: _Grasp, hand: Pose, time_s: float, part_quat_xyzw: np.ndarray
                ) -> tuple[SpringCommand, float, float, np.ndarray, CouplingGains, CouplingGains]:
        """The spring of an update at ``time_s`` in the grasp's current space, with the update interval [s], the
        timestep the gains are clamped for [s], the twist error to ``part_quat_xyzw`` (world, rad) and the gains."""
        config = self.config
        dt_s = time_s - grasp.t_last_s
        # Evaluated in the physics, the spring acts over one physics step whatever the update interval.
        timestep_s = config.timestep_s if config.spring_in_physics else max(config.timestep_s, dt_s)
        # displacement of the hand since the grasp, and the part's target
        hand_translation_m = hand.position_m - grasp.hand_at_grasp.position_m
        target_position_m = grasp.part_at_grasp.position_m + hand_translation_m
        target_quat_xyzw, twist_error_world_rad = follower_kernel.spring_target_rotation(
            hand.quat_xyzw, grasp.hand_at_grasp.quat_xyzw, grasp.part_at_grasp.quat_xyzw, part_quat_xyzw)
        hand_velocity = (hand.position_m - grasp.hand_last.position_m) / dt_s
        hand_angular_velocity = rotation_displacement_rotvec(hand.quat_xyzw, grasp.hand_last.quat_xyzw) / dt_s
        space = grasp.constrained
        force_gains = self._coupling(grasp.force.current[space], grasp.mass_kg, timestep_s)
        torque_gains = self._coupling(grasp.torque.current[space], grasp.inertia_min_kg_m2, timestep_s)
        spring = SpringCommand(target_position_m, target_quat_xyzw, force_gains.stiffness, force_gains.damping,
                               torque_gains.stiffness, torque_gains.damping, hand_velocity, hand_angular_velocity)
        return spring, dt_s, timestep_s, twist_error_world_rad, force_gains, torque_gains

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
        tuning = grasp.spring(kind)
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
        tuning = grasp.spring(kind)
        space = grasp.constrained
        history.set_stiffness(kind, space, stiffness)
        other = tuning.current[not space] or history.stiffness(kind, not space)
        free_value, constrained_value = (other, stiffness) if space else (stiffness, other)
        record = self.table.record_force if kind == "force" else self.table.record_torque
        row = record(grasp.mass_kg, free_value, constrained_value)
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
            force=grasp.force.state(space, force_gains, force_eval),
            torque=grasp.torque.state(space, torque_gains, torque_eval),
            elongation_world_m=elongation_world_m,
            twist_error_world_rad=twist_error_world_rad,
            hard_to_assemble=grasp.over_max_force,
            commanded_displacement_m=float(np.linalg.norm(hand.position_m - grasp.hand_at_grasp.position_m)),
            mass_class=int(self.table.scheme.class_index(grasp.mass_kg)),
        )
