"""The physics node's parameters: names, defaults and checks, read in one call."""

from __future__ import annotations

import math
from dataclasses import dataclass

from rclpy.node import Node

from virdas_ros.core.errors import InputError
from virdas_ros.core.interference import DEFAULT_EPISODE_GAP_S, DEFAULT_TOLERANCE_M
from virdas_ros.physics.factory import ENGINES
from virdas_ros.physics.interface import MODES
from virdas_ros.physics.joints import DEFAULT_JOINT_DESIGN, JOINT_DESIGNS


@dataclass(frozen=True)
class PhysicsParameters:
    """The physics node's parameters after their checks.

    scene, rate_hz (1000), mode (physical|geometric), joint_design (chain|projection),
    engine (bullet|reference: the RK4 reference integrator, scenes without contacts only),
    use_clock_lockstep, replay_inputs ("": a recording whose hand wrenches, springs and joint specs
    are re-simulated on its clock; needs use_clock_lockstep), publish_clock, publish_rate_hz (100),
    markers_rate_hz (10), contacts_rate_hz (100: the contacts are classified at most this often, which costs
    more than a step when parts touch), wrench_timeout_s (0.2), geometric_stiffness_n_per_m (100),
    geometric_stiffness_nm_per_rad (1), geometric_time_constant_s (0.05), interference (true: in
    geometric mode a moved part stops at contact), interference_tolerance_m (1e-4),
    interference_episode_gap_s (0.1), max_steps_per_tick (100), checkpoint_file (""),
    checkpoint_period_s (0.1), checkpoint_max_age_s (60), resume_wait_s (20), max_clock_jump_s (1: a
    lockstep /clock further ahead than this is skipped with a REJECTED_INPUT event, not stepped),
    spring_timeout_s (1: a hand spring older than this gives no force, the controller is taken for
    gone; the controller itself sends an empty spring when the tracker falls silent), spring_extrapolate
    (true: the spring's target moves on with the hand's velocity since its stamp), step_on_spring (true: on
    the wall clock a new spring takes the steps due at once and publishes their part states), follow_hand_pose
    (true: on the wall clock the physics also takes /hand/pose and moves the held spring on to each newer hand
    pose at once, without waiting for the controller's spring of it; see ``physics/hand_input.py``), tick_lead_s
    (0.003: on the wall clock, after a state that answered new hand input, the next tick comes this long before a
    publish period has passed, so that the next answer has little left to step; 0 keeps the ticks on their own
    phase; ``core/scene_clock.TickPhase``).
    """

    scene: str
    rate_hz: float
    mode: str
    joint_design: str
    engine: str
    use_clock_lockstep: bool
    replay_inputs: str
    publish_clock: bool
    publish_rate_hz: float
    markers_rate_hz: float
    contacts_rate_hz: float
    wrench_timeout_s: float
    spring_timeout_s: float
    spring_extrapolate: bool
    geometric_stiffness_n_per_m: float
    geometric_stiffness_nm_per_rad: float
    geometric_time_constant_s: float
    interference: bool
    interference_tolerance_m: float
    interference_episode_gap_s: float
    max_steps_per_tick: int
    checkpoint_file: str
    checkpoint_period_s: float
    checkpoint_max_age_s: float
    resume_wait_s: float
    max_clock_jump_s: float
    step_on_spring: bool
    follow_hand_pose: bool
    tick_lead_s: float

    @property
    def timestep_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def steps_per_publish(self) -> int:
        """Engine steps per published state (1 for a publish rate <= 0)."""
        return max(1, int(round(self.rate_hz / self.publish_rate_hz))) if self.publish_rate_hz > 0 else 1

    @property
    def publishes_per_contacts(self) -> int:
        """Published states per classification of the contacts (at least 1: every publish)."""
        if self.publish_rate_hz <= 0 or self.contacts_rate_hz <= 0:
            return 1
        return max(1, int(round(self.publish_rate_hz / self.contacts_rate_hz)))

    @property
    def markers_period_s(self) -> float:
        return 1.0 / max(self.markers_rate_hz, 1e-3)

    def hand_input_options(self) -> dict:
        """``HandInput``'s keyword arguments beyond the engine."""
        return {"wrench_timeout_s": self.wrench_timeout_s, "spring_timeout_s": self.spring_timeout_s,
                "spring_extrapolate": self.spring_extrapolate, "geometric_time_constant_s": self.geometric_time_constant_s,
                "geometric_stiffness": (self.geometric_stiffness_n_per_m, self.geometric_stiffness_nm_per_rad),
                # On simulated time the spring moves with the controller's springs alone: the lockstep barrier
                # orders those, not the poses' arrival here, so that a replay does not depend on the machine.
                "follow_hand_pose": self.follow_hand_pose and not self.use_clock_lockstep and not self.replay_inputs}

    def engine_options(self) -> dict:
        """The engine factory's keyword arguments beyond the scene."""
        options: dict = {"timestep_s": self.timestep_s, "mode": self.mode, "joint_design": self.joint_design}
        if self.engine != "bullet":  # a factory for one engine needs no choice
            options["engine"] = self.engine
        elif self.mode == "geometric":  # the reference engine has no contacts to check
            options.update(interference=self.interference, interference_tolerance_m=self.interference_tolerance_m)
        return options


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise InputError(message)


def declare_physics_parameters(node: Node) -> PhysicsParameters:
    """Declare and check every parameter; InputError naming the first bad one."""
    def declare(name: str, default):
        return node.declare_parameter(name, default).value

    scene = declare("scene", "")
    rate_hz = float(declare("rate_hz", 1000.0))
    mode = declare("mode", "physical")
    design = declare("joint_design", DEFAULT_JOINT_DESIGN)
    engine = declare("engine", "bullet")
    lockstep = bool(declare("use_clock_lockstep", False))
    replay_inputs = declare("replay_inputs", "")
    publish_clock = bool(declare("publish_clock", False))
    publish_rate_hz = float(declare("publish_rate_hz", 100.0))
    markers_rate_hz = float(declare("markers_rate_hz", 10.0))
    contacts_rate_hz = float(declare("contacts_rate_hz", 100.0))
    wrench_timeout_s = float(declare("wrench_timeout_s", 0.2))
    spring_timeout_s = float(declare("spring_timeout_s", 1.0))
    spring_extrapolate = bool(declare("spring_extrapolate", True))
    _check(math.isfinite(spring_timeout_s) and spring_timeout_s > 0,
           f"parameter spring_timeout_s must be > 0, got {spring_timeout_s}")
    stiffness_n_per_m = float(declare("geometric_stiffness_n_per_m", 100.0))
    stiffness_nm_per_rad = float(declare("geometric_stiffness_nm_per_rad", 1.0))
    time_constant_s = float(declare("geometric_time_constant_s", 0.05))
    interference = bool(declare("interference", True))
    tolerance_m = float(declare("interference_tolerance_m", DEFAULT_TOLERANCE_M))
    gap_s = float(declare("interference_episode_gap_s", DEFAULT_EPISODE_GAP_S))
    max_steps_per_tick = int(declare("max_steps_per_tick", 100))
    checkpoint_file = declare("checkpoint_file", "")
    checkpoint_period_s = float(declare("checkpoint_period_s", 0.1))
    checkpoint_max_age_s = float(declare("checkpoint_max_age_s", 60.0))
    resume_wait_s = float(declare("resume_wait_s", 20.0))
    max_clock_jump_s = float(declare("max_clock_jump_s", 1.0))
    step_on_spring = bool(declare("step_on_spring", True))
    follow_hand_pose = bool(declare("follow_hand_pose", True))
    tick_lead_s = float(declare("tick_lead_s", 0.003))
    _check(math.isfinite(tick_lead_s) and tick_lead_s >= 0.0, f"parameter tick_lead_s must be >= 0, got {tick_lead_s}")
    _check(bool(scene), "parameter scene must name a scene file (docs/scene-format.md)")
    _check(math.isfinite(tolerance_m) and tolerance_m >= 0.0,
           f"parameter interference_tolerance_m must be >= 0, got {tolerance_m}")
    _check(math.isfinite(gap_s) and gap_s >= 0.0, f"parameter interference_episode_gap_s must be >= 0, got {gap_s}")
    _check(math.isfinite(rate_hz) and 10.0 <= rate_hz <= 100_000.0, f"parameter rate_hz must be in [10, 100000], got {rate_hz}")
    _check(mode in MODES, f"parameter mode must be one of {', '.join(MODES)}, got {mode!r}")
    _check(design in JOINT_DESIGNS, f"parameter joint_design must be one of {', '.join(JOINT_DESIGNS)}, got {design!r}")
    _check(engine in ENGINES, f"parameter engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    _check(not (lockstep and publish_clock),
           "use_clock_lockstep and publish_clock exclude each other (the node would follow itself)")
    _check(lockstep or not replay_inputs,
           "parameter replay_inputs needs use_clock_lockstep:=true (the recorded clock drives it)")
    _check(not (checkpoint_file and replay_inputs),
           "checkpoint_file and replay_inputs exclude each other (a re-simulation starts from the scene)")
    _check(math.isfinite(checkpoint_period_s) and checkpoint_period_s > 0,
           f"parameter checkpoint_period_s must be > 0, got {checkpoint_period_s}")
    return PhysicsParameters(
        scene, rate_hz, mode, design, engine, lockstep, replay_inputs, publish_clock, publish_rate_hz, markers_rate_hz,
        contacts_rate_hz, wrench_timeout_s, spring_timeout_s, spring_extrapolate, stiffness_n_per_m, stiffness_nm_per_rad,
        time_constant_s, interference, tolerance_m, gap_s, max_steps_per_tick, checkpoint_file, checkpoint_period_s,
        checkpoint_max_age_s, resume_wait_s, max_clock_jump_s, step_on_spring, follow_hand_pose, tick_lead_s)
