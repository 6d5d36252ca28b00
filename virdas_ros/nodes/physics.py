"""Physics node: steps the scene's engine, applies hand wrenches and joint specs, publishes states, contacts, markers, /clock."""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import cast

import numpy as np
from scipy.spatial.transform import Rotation
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, Quaternion, Twist, Vector3, WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from virdas_msgs.msg import (
    AssemblyEvent, ContactConstraint, ContactConstraintArray, HandSpring, JointSpecArray, PartState, PartStateArray,
    StiffnessState,
)
from virdas_ros.core.coupling import HandSpring as Spring
from virdas_ros.core.coupling import spring_target, spring_wrench
from virdas_ros.core.errors import InputError, PhysicsError, VirdasError
from virdas_ros.core.interference import DEFAULT_EPISODE_GAP_S, DEFAULT_TOLERANCE_M, InterferenceEpisodes
from virdas_ros.core.joint_motion import WORLD, JointDef
from virdas_ros.core.joint_ranges import UNLIMITED, JointRanges, RangeConflict, declared_joints, guard_ranges
from virdas_ros.core.pace import PaceMonitor, PaceReport
from virdas_ros.physics.checkpoint import Checkpoint, CheckpointError, read_checkpoint, scene_digest, write_checkpoint
from virdas_ros.physics.factory import ENGINES, make_engine
from virdas_ros.physics.interface import MODES, InterferenceReporting, PartOutputs, PhysicsEngine
from virdas_ros.physics.joints import DEFAULT_JOINT_DESIGN, JOINT_DESIGNS
from virdas_ros.physics.scene_loader import load_scene
from virdas_ros.ros.conversions import (
    array_to_point, array_to_vector3, arrays_to_pose, point_to_array, quaternion_to_array, seconds_to_time,
    wrench_to_arrays,
)
from virdas_ros.ros.lockstep import LockstepAcknowledger
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.subscriptions import take_waiting
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS, CLOCK, EVENT_QOS, HAND_SPRING, HAND_WRENCH, JOINT_SPECS, LATCHED_QOS, MARKERS, PART_CONTACTS, PART_STATES,
    SCENE_FRAME, STIFFNESS_STATE, STREAM_QOS,
)
from virdas_ros.ros.log_gate import log_due


def _seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


# Clock values above this [s] (about 11.6 days) are wall-clock times, not a simulated clock.
ABSOLUTE_CLOCK_S = 1.0e6


def load_replay_inputs(path: str) -> list[tuple[float, object]]:
    """The hand wrenches and joint specs of a recorded session, by receive time [s], in order."""
    from rclpy.serialization import deserialize_message

    from virdas_ros.bag.reader import BagReader

    types = {HAND_WRENCH: WrenchStamped, HAND_SPRING: HandSpring, JOINT_SPECS: JointSpecArray}
    inputs = sorted(((m.log_time_ns * 1e-9, deserialize_message(m.data, types[m.topic]))
                     for m in BagReader(path).messages(topics=list(types))), key=lambda item: item[0])
    if not inputs:
        raise InputError(f"{path}: no {HAND_SPRING}, {HAND_WRENCH} or {JOINT_SPECS} messages to re-simulate")
    return inputs


def _pose_matrix(pose) -> np.ndarray | None:
    """(4, 4) of a geometry_msgs/Pose; None for an unset (zero) or non-finite one."""
    quaternion = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
    position = point_to_array(pose.position)
    norm = float(np.linalg.norm(quaternion))
    if not (np.all(np.isfinite(position)) and np.isfinite(norm) and abs(norm - 1.0) < 1e-3):
        return None
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat(quaternion / norm).as_matrix()
    matrix[:3, 3] = position
    return matrix


def joint_def_from_msg(spec, parent2world: np.ndarray | None = None) -> JointDef | None:
    """A JointSpec as a scene-frame JointDef; None for "free" (nothing to realize).

    The spec's geometry is in its parent's frame; ``parent2world`` (4, 4) is the parent's pose
    now (None for "world"). Ranges: -inf/+inf are unbounded sides; lower >= upper (e.g. the
    message default 0, 0) is unlimited.
    """
    if spec.type == "free":
        return None
    rotation = np.eye(3) if parent2world is None else parent2world[:3, :3]
    origin = np.zeros(3) if parent2world is None else parent2world[:3, 3]

    def point(v):
        return rotation @ point_to_array(v) + origin

    def vector(v):
        array = point_to_array(v)
        return rotation @ array if np.linalg.norm(array) > 0 else None
    translation = (spec.translation_lower_m, spec.translation_upper_m)
    rotation_range = (spec.rotation_lower_rad, spec.rotation_upper_rad)
    try:
        return JointDef.make(
            spec.name, spec.type, spec.parent, spec.child,
            axis_point_m=point(spec.axis_point), axis_direction=vector(spec.axis_direction),
            plane_point_m=point(spec.plane_point), plane_normal=vector(spec.plane_normal),
            center_m=point(spec.center),
            translation_range_m=translation, rotation_range_rad=rotation_range)
    except InputError as error:
        raise PhysicsError(str(error)) from None


class PhysicsNode(Node):
    """Runs a physics engine (``make_engine``: BulletEngine or ReferenceEngine) on ``scene`` at ``rate_hz``;
    see docs/scene-format.md and the module docstring.

    Parameters: scene, rate_hz (1000), mode (physical|geometric), joint_design (chain|projection),
    engine (bullet|reference: the RK4 reference integrator, scenes without contacts only),
    use_clock_lockstep, publish_clock, publish_rate_hz (100), markers_rate_hz (10),
    wrench_timeout_s (0.2), geometric_stiffness_n_per_m (100), geometric_stiffness_nm_per_rad (1),
    geometric_time_constant_s (0.05), interference (true: in geometric mode a moved part stops at contact),
    interference_tolerance_m (1e-4), interference_episode_gap_s (0.1), max_steps_per_tick (100), checkpoint_file (""),
    checkpoint_period_s (0.1), checkpoint_max_age_s (60), resume_wait_s (20), max_clock_jump_s (1: a
    lockstep /clock further ahead than this is skipped with a REJECTED_INPUT event, not stepped),
    spring_timeout_s (1: a hand spring older than this gives no force, the controller is taken for
    gone; the controller itself sends an empty spring when the tracker falls silent), spring_extrapolate (true).

    With ``checkpoint_file`` set, the node writes its state there every ``checkpoint_period_s``
    of wall time and, when it starts and finds a checkpoint of the same scene file younger than
    ``checkpoint_max_age_s``, resumes from it instead of the scene's initial poses: a physics
    process killed and restarted mid-session goes on where it was (docs/reliability.md). A
    resumed node holds its simulation until the first hand wrench arrives: until discovery has
    matched it with the stiffness controller (up to 8 s after a SIGKILL on a loaded machine, even
    when the controller's publisher is already in the graph) a held part would fall out of the
    hand. It goes on without one after ``resume_wait_s``.
    """

    def __init__(self, *, context=None, node_name: str = "physics",
                 engine_factory: Callable[..., PhysicsEngine] = make_engine, **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        declare = lambda name, default: self.declare_parameter(name, default).value  # noqa: E731
        scene_path = declare("scene", "")
        rate_hz = float(declare("rate_hz", 1000.0))
        mode = declare("mode", "physical")
        design = declare("joint_design", DEFAULT_JOINT_DESIGN)
        engine = declare("engine", "bullet")
        self.lockstep = bool(declare("use_clock_lockstep", False))
        replay_inputs = declare("replay_inputs", "")
        self.time_origin_s = 0.0  # scene time of engine time 0: the first /clock in lockstep
        self.clock_started = False
        self.replay_origin_fixed = bool(replay_inputs)
        self.publish_clock = bool(declare("publish_clock", False))
        publish_rate_hz = float(declare("publish_rate_hz", 100.0))
        self.steps_per_publish = max(1, int(round(rate_hz / publish_rate_hz))) if publish_rate_hz > 0 else 1
        self.markers_period_s = 1.0 / max(float(declare("markers_rate_hz", 10.0)), 1e-3)
        self.wrench_timeout_s = float(declare("wrench_timeout_s", 0.2))
        # The hand spring (/hand/spring) is evaluated at every step; older than this it gives no force
        # (the stiffness controller's tracker timeout: a silent controller lets go).
        self.spring_timeout_s = float(declare("spring_timeout_s", 1.0))
        self.spring_extrapolate = bool(declare("spring_extrapolate", True))
        if not (math.isfinite(self.spring_timeout_s) and self.spring_timeout_s > 0):
            raise InputError(f"parameter spring_timeout_s must be > 0, got {self.spring_timeout_s}")
        self.geometric_stiffness = (float(declare("geometric_stiffness_n_per_m", 100.0)),
                                    float(declare("geometric_stiffness_nm_per_rad", 1.0)))
        self.geometric_time_constant_s = float(declare("geometric_time_constant_s", 0.05))
        interference = bool(declare("interference", True))
        interference_tolerance_m = float(declare("interference_tolerance_m", DEFAULT_TOLERANCE_M))
        interference_gap_s = float(declare("interference_episode_gap_s", DEFAULT_EPISODE_GAP_S))
        self.max_steps_per_tick = int(declare("max_steps_per_tick", 100))
        self.checkpoint_file = declare("checkpoint_file", "")
        self.checkpoint_period_s = float(declare("checkpoint_period_s", 0.1))
        checkpoint_max_age_s = float(declare("checkpoint_max_age_s", 60.0))
        resume_wait_s = float(declare("resume_wait_s", 20.0))
        self.max_clock_jump_s = float(declare("max_clock_jump_s", 1.0))
        if not scene_path:
            raise InputError("parameter scene must name a scene file (docs/scene-format.md)")
        if not (math.isfinite(interference_tolerance_m) and interference_tolerance_m >= 0.0):
            raise InputError(f"parameter interference_tolerance_m must be >= 0, got {interference_tolerance_m}")
        if not (math.isfinite(interference_gap_s) and interference_gap_s >= 0.0):
            raise InputError(f"parameter interference_episode_gap_s must be >= 0, got {interference_gap_s}")
        if not (math.isfinite(rate_hz) and 10.0 <= rate_hz <= 100_000.0):
            raise InputError(f"parameter rate_hz must be in [10, 100000], got {rate_hz}")
        if mode not in MODES:
            raise InputError(f"parameter mode must be one of {', '.join(MODES)}, got {mode!r}")
        if design not in JOINT_DESIGNS:
            raise InputError(f"parameter joint_design must be one of {', '.join(JOINT_DESIGNS)}, got {design!r}")
        if engine not in ENGINES:
            raise InputError(f"parameter engine must be one of {', '.join(ENGINES)}, got {engine!r}")
        if self.lockstep and self.publish_clock:
            raise InputError("use_clock_lockstep and publish_clock exclude each other (the node would follow itself)")
        if self.checkpoint_file and replay_inputs:
            raise InputError("checkpoint_file and replay_inputs exclude each other (a re-simulation starts from the scene)")
        if not (math.isfinite(self.checkpoint_period_s) and self.checkpoint_period_s > 0):
            raise InputError(f"parameter checkpoint_period_s must be > 0, got {self.checkpoint_period_s}")
        self.scene = load_scene(scene_path)
        # The scene's joints bound every joint spec of the same pair: a spec may narrow their ranges, never widen them.
        self.declared_joints = declared_joints(self.scene.spec.joints, {p.name: p.part2world for p in self.scene.spec.parts})
        # resolved once: a path resolution per part per marker message is a filesystem walk
        self.mesh_uris = {part.name: Path(part.spec.mesh_path).resolve().as_uri() for part in self.scene.parts}
        engine_option = {} if engine == "bullet" else {"engine": engine}  # a factory for one engine needs no choice
        if engine == "bullet" and mode == "geometric":  # the reference engine has no contacts to check
            engine_option.update(interference=interference, interference_tolerance_m=interference_tolerance_m)
        self.engine = engine_factory(self.scene, timestep_s=1.0 / rate_hz, mode=mode, joint_design=design, **engine_option)
        self.wrenches: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
        self.springs: dict[str, tuple[Spring, float]] = {}  # part -> (spring, engine time received)
        # Once a spring has come, /hand/wrench is the viewers' copy of its wrench, not an input.
        self.spring_seen = False
        self.geometric_goals: dict[str, tuple[np.ndarray, Rotation]] = {}
        self.geometric_grasp_poses: dict[str, np.ndarray] = {}
        # Where the hand asks each held part to be (geometric mode): the depth an interference event reports.
        self.geometric_targets: dict[str, tuple[np.ndarray, Rotation]] = {}
        self.interference_episodes = InterferenceEpisodes(interference_gap_s)
        self.state_publisher = self.create_publisher(PartStateArray, PART_STATES, STREAM_QOS)
        self.contact_publisher = self.create_publisher(ContactConstraintArray, PART_CONTACTS, STREAM_QOS)
        self.marker_publisher = self.create_publisher(MarkerArray, MARKERS, 10)
        self.event_publisher = self.create_publisher(AssemblyEvent, ASSEMBLY_EVENTS, EVENT_QOS)
        self.clock_publisher = self.create_publisher(Clock, CLOCK, 10) if self.publish_clock else None
        # Re-simulation: the wrenches and joint specs come from a recorded session, each applied at
        # its recorded time on the recorded clock, so every run steps through the same inputs.
        self.replay: collections.deque[tuple[float, object]] = collections.deque()
        if replay_inputs:
            if not self.lockstep:
                raise InputError("parameter replay_inputs needs use_clock_lockstep:=true (the recorded clock drives it)")
            self.replay = collections.deque(load_replay_inputs(replay_inputs))
            # Engine time 0 is the first recorded input, whatever clock message arrives first.
            self.time_origin_s = self.replay[0][0]
            self.get_logger().info(f"re-simulating {len(self.replay)} recorded inputs from {replay_inputs}")
        self._input_subscriptions = []  # (subscription, handler): taken before each lockstep step
        if not replay_inputs:
            self._input_subscriptions += [
                (self.create_subscription(JointSpecArray, JOINT_SPECS, self.on_joint_specs, LATCHED_QOS), self.on_joint_specs),
                (self.create_subscription(HandSpring, HAND_SPRING, self.on_spring, STREAM_QOS), self.handle_spring),
                (self.create_subscription(WrenchStamped, HAND_WRENCH, self.on_wrench, STREAM_QOS), self.handle_wrench)]
            self._spring_subscription, self._wrench_subscription = (self._input_subscriptions[1][0],
                                                                    self._input_subscriptions[2][0])
        # Geometric mode turns the wrench back into the displacement the stiffness controller's
        # spring asked for, so it divides by that spring's own stiffness when it knows it.
        self._stiffness_subscription = self.create_subscription(StiffnessState, STIFFNESS_STATE, self.on_stiffness_states,
                                                                STREAM_QOS)
        self._input_subscriptions.append((self._stiffness_subscription, self.on_stiffness_state))
        self.last_markers_s = -math.inf
        self.steps_behind = 0
        self.pace = PaceMonitor()
        self.scene_sha256 = scene_digest(scene_path) if self.checkpoint_file else ""
        self.last_checkpoint_wall_s = -math.inf
        resumed_outage_s = self.resume_from_checkpoint(checkpoint_max_age_s) if self.checkpoint_file else None
        # After a resume the simulation stands still until the first hand wrench (or the wait ends).
        self.holding_until_s = time.monotonic() + resume_wait_s if resumed_outage_s is not None else -math.inf
        self.last_states_stamp = Time()  # of the newest part states published
        self.last_clock_s: float | None = None
        if self.lockstep:
            clock_subscription = self.create_subscription(Clock, CLOCK, self.on_clock, 10)
            self._clock_topic = clock_subscription.topic_name
            self.lockstep_acks = LockstepAcknowledger(self, [self._clock_topic])
        else:
            if resumed_outage_s is not None:
                # Stamps go on from the wall time now: the outage is a gap, not a rewind.
                self.time_origin_s += resumed_outage_s
            self.wall_start_s = time.monotonic() - self.engine.time
            self.create_timer(1.0 / publish_rate_hz, self.on_tick)
        self.get_logger().info(f"scene {self.scene.spec.name!r}: {len(self.engine.part_names)} parts, "
                               f"{len(self.engine.joints)} joints, {rate_hz:g} Hz, {mode}, {engine} engine, {design} joints")

    # --- checkpoint --------------------------------------------------------------------------
    def resume_from_checkpoint(self, max_age_s: float) -> float | None:
        """Restore the checkpoint if there is a usable one; its age [s], or None (starting from the scene)."""
        if not Path(self.checkpoint_file).exists():
            self.get_logger().info(f"no checkpoint at {self.checkpoint_file}: starting from the scene")
            return None
        try:
            checkpoint = read_checkpoint(self.checkpoint_file, self.scene_sha256)
            age_s = max(0.0, time.time() - checkpoint.written_wall_s)
            if age_s > max_age_s:
                raise CheckpointError(f"{self.checkpoint_file}: {age_s:.1f} s old, more than checkpoint_max_age_s "
                                      f"{max_age_s:g} s")
        except VirdasError as error:
            self.get_logger().warning(f"not resuming: {error}; starting from the scene")
            return None
        initial_state, initial_joints = self.engine.get_state(), tuple(self.engine.joints.values())
        try:
            self.engine.set_state(checkpoint.state)
            self.engine.set_joints(checkpoint.joints)
        except VirdasError as error:  # e.g. the scene's parts differ: back to the scene as it was
            self.engine.set_state(initial_state)
            self.engine.set_joints(initial_joints)
            self.get_logger().warning(f"not resuming from {self.checkpoint_file}: {error}; starting from the scene")
            return None
        self.time_origin_s = checkpoint.time_origin_s
        self.steps_done = int(round(checkpoint.state.time_s / self.engine.timestep))
        self.get_logger().warning(
            f"resumed from checkpoint {self.checkpoint_file} ({age_s:.2f} s old): engine time "
            f"{checkpoint.state.time_s:.3f} s, joints {sorted(j.name for j in checkpoint.joints)}")
        return age_s

    def holding_for_resume(self) -> bool:
        """True while a resumed node waits for its first hand wrench (the stiffness controller sends one
        per hand pose, held or not); ends the hold after ``resume_wait_s`` without one."""
        if self.holding_until_s == -math.inf:
            return False
        if time.monotonic() < self.holding_until_s:
            return True
        self.end_resume_hold("no hand wrench within resume_wait_s")
        return False

    def end_resume_hold(self, why: str) -> None:
        if self.holding_until_s == -math.inf:
            return
        self.holding_until_s = -math.inf
        if not self.lockstep:  # wall time spent holding is a gap in the stamps, not simulated time
            now_s = time.monotonic()
            self.time_origin_s += now_s - self.wall_start_s - self.engine.time
            self.wall_start_s = now_s - self.engine.time
        self.get_logger().info(f"simulation goes on from the checkpoint: {why}")

    def maybe_checkpoint(self) -> None:
        now_s = time.monotonic()
        if not self.checkpoint_file or now_s - self.last_checkpoint_wall_s < self.checkpoint_period_s:
            return
        self.last_checkpoint_wall_s = now_s
        try:
            write_checkpoint(self.checkpoint_file, Checkpoint(
                self.scene_sha256, self.engine.get_state(), tuple(self.engine.joints.values()),
                self.time_origin_s, time.time()))
        except (OSError, ValueError) as error:  # ValueError: a non-finite state, which JSON cannot hold
            if log_due(self, "checkpoint", 10.0):
                self.get_logger().error(f"cannot write checkpoint {self.checkpoint_file}: {error}")

    # --- inputs ------------------------------------------------------------------------------
    def on_wrench(self, message: WrenchStamped) -> None:
        """A hand wrench, and every one already waiting behind it, in order: the held wrench is the
        newest (one per executor wake-up would fall behind a fast stiffness controller)."""
        self.handle_wrench(message)
        for waiting in take_waiting(self._wrench_subscription):
            self.handle_wrench(waiting)

    def handle_wrench(self, message: WrenchStamped) -> None:
        self.end_resume_hold("the hand wrench is back")
        if self.spring_seen:  # the spring is the input; this wrench is the copy for viewers
            return
        part = message.header.frame_id
        if not part:  # the stiffness controller holds nothing: no hand force on any part
            self.wrenches.clear()
            self.geometric_goals.clear()
            self.geometric_grasp_poses = {}
            return
        try:
            if part not in self.engine.part_names:
                raise InputError(f"hand wrench names unknown part {part!r} in header.frame_id")
            force_n, torque_nm = wrench_to_arrays(message.wrench, f"hand wrench on {part!r}")
        except VirdasError as error:
            self.reject(str(error), [part] if part else [])
            return
        self.wrenches[part] = (force_n, torque_nm, self.engine.time)
        if self.engine.mode == "geometric":
            # In geometric mode the stiffness controller sends F = Cf P0 and tau = Cs theta0 k0,
            # measured from the part's pose at the grasp: the goal is that pose moved by F / Cf
            # and turned by tau / Cs, which the part approaches within its joints' free motion.
            com2world = self.engine.com2world(part)
            if part not in self.geometric_grasp_poses:
                self.geometric_grasp_poses = {part: com2world.copy()}
            at_grasp = self.geometric_grasp_poses[part]
            goal_m = at_grasp[:3, 3] + com2world[:3, :3] @ force_n / self.geometric_stiffness[0]
            goal_rotation = Rotation.from_rotvec(com2world[:3, :3] @ torque_nm / self.geometric_stiffness[1]) \
                * Rotation.from_matrix(at_grasp[:3, :3])
            self.geometric_goals[part] = (goal_m, goal_rotation)

    def on_spring(self, message: HandSpring) -> None:
        """A hand spring, and every one already waiting behind it, in order: the newest is the one
        evaluated. One per executor wake-up let the queue (depth 1000) fill while the ticks took the
        CPU, and the part then followed a hand of seconds ago."""
        self.handle_spring(message)
        for waiting in take_waiting(self._spring_subscription):
            self.handle_spring(waiting)

    def handle_spring(self, message: HandSpring) -> None:
        """The stiffness controller's spring for the held part ("" = nothing held), evaluated from the next step on."""
        self.end_resume_hold("the hand spring is back")
        self.spring_seen = True
        part = message.part
        if not part:
            self.springs.clear()
            self.wrenches.clear()
            return
        try:
            if part not in self.engine.part_names:
                raise InputError(f"hand spring names unknown part {part!r}")
            spring = Spring.validated(
                part, _seconds(message.header.stamp), point_to_array(message.target_position),
                quaternion_to_array(message.target_orientation), message.force_stiffness_n_per_m,
                message.torque_stiffness_nm_per_rad, message.force_damping_n_s_per_m,
                message.torque_damping_nm_s_per_rad, point_to_array(message.hand_linear_velocity),
                point_to_array(message.hand_angular_velocity), point_to_array(message.carried_force), message.geometric)
        except VirdasError as error:
            self.reject(str(error), [part])
            return
        self.springs = {part: (spring, self.engine.time)}  # one part is held at a time

    def on_stiffness_states(self, message: StiffnessState) -> None:
        """A stiffness state and every one waiting behind it (the newest holds)."""
        self.on_stiffness_state(message)
        for waiting in take_waiting(self._stiffness_subscription):
            self.on_stiffness_state(waiting)

    def on_stiffness_state(self, message: StiffnessState) -> None:
        if (message.grasped and math.isfinite(message.force_stiffness_n_per_m) and message.force_stiffness_n_per_m > 0
                and math.isfinite(message.torque_stiffness_nm_per_rad) and message.torque_stiffness_nm_per_rad > 0):
            self.geometric_stiffness = (message.force_stiffness_n_per_m, message.torque_stiffness_nm_per_rad)

    def on_joint_specs(self, message: JointSpecArray) -> None:
        joints = []
        for spec in message.joints:
            try:
                if spec.type == "other":
                    raise PhysicsError(f"joint {spec.name!r}: type 'other' has no realization; the parts stay unjoined")
                if spec.parent != WORLD and spec.parent not in self.engine.part_names:
                    raise PhysicsError(f"joint {spec.name!r}: unknown parent part {spec.parent!r}")
                parent2world = None if spec.parent == WORLD else self.engine.part2world(spec.parent)
                joint = joint_def_from_msg(spec, parent2world)
                if joint is not None:
                    joint = dataclasses.replace(joint, child2parent=_pose_matrix(spec.child2parent))
                if joint is None:
                    continue
                joint = self._within_declared_ranges(spec, joint)
                self.engine.validate_joint(joint)
                joints.append(joint)
            except RangeConflict as error:
                kept = self.engine.joints.get(spec.name)
                self.reject(f"{error}; {'the joint is kept as it was' if kept else 'the joint is not formed'}",
                            [p for p in (spec.parent, spec.child) if p and p != WORLD])
                if kept is not None:
                    joints.append(kept)
            except VirdasError as error:
                self.reject(str(error), [p for p in (spec.parent, spec.child) if p and p != WORLD])
        try:
            changes = self.engine.set_joints(joints)
        except VirdasError as error:
            self.reject(str(error), [])
            return
        if changes.added or changes.changed or changes.removed:
            self.get_logger().info(f"joints added {list(changes.added)}, changed {list(changes.changed)}, "
                                   f"removed {list(changes.removed)}")

    def _within_declared_ranges(self, spec, joint: JointDef) -> JointDef:
        """``joint`` with its ranges bounded by the scene's joint of the pair (an event says when they were narrowed)."""
        sent = JointRanges(joint.rotation_range_rad or UNLIMITED, joint.translation_range_m or UNLIMITED)
        axis = point_to_array(spec.axis_direction)
        guard = guard_ranges(self.declared_joints.get((spec.parent, spec.child)), spec.type,
                             axis if np.linalg.norm(axis) > 0 else None, _pose_matrix(spec.child2parent), sent, spec.name)
        if guard.note is not None:
            self.reject(guard.note, [p for p in (spec.parent, spec.child) if p != WORLD])
        if guard.ranges == sent:
            return joint

        def bounded(bounds):
            return None if bounds == UNLIMITED else bounds
        return dataclasses.replace(joint, rotation_range_rad=bounded(guard.ranges.rotation_rad),
                                   translation_range_m=bounded(guard.ranges.translation_m))

    def on_clock(self, message: Clock) -> None:
        """Step to the clock and acknowledge it (the bag player's lockstep barrier).

        Whatever was sent before this clock (wrenches, joint specs, stiffness states) is taken first:
        an executor may serve the clock before them, and they belong to the time before it. A clock
        that brings no step (the first, or one sent again) publishes the current states, so that a
        node that joined late gets them.
        """
        for subscription, handle in self._input_subscriptions:
            for waiting in take_waiting(subscription):
                handle(waiting)
        target_s = _seconds(message.clock)
        published = self.steps_done
        self.step_to_clock(target_s)
        if self.steps_done == published and (self.last_clock_s is None or target_s <= self.last_clock_s):
            self.publish_outputs()
        self.last_clock_s = target_s
        self.lockstep_acks.ack(self._clock_topic, message.clock, self.last_states_stamp)

    def step_to_clock(self, target_s: float) -> None:
        if self.holding_for_resume():
            # Re-based at every tick while holding, so the clock time of the hold is not caught up.
            self.clock_started = True
            self.time_origin_s = target_s - self.engine.time
            return
        if not self.clock_started:  # engine time 0 is the first clock: a recording's clock is absolute
            self.clock_started = True
            # A simulated clock that starts near zero is taken as it is; an absolute one (a
            # recording's wall-clock time) is re-based so that engine time 0 is its first tick.
            if not self.replay_origin_fixed and target_s > ABSOLUTE_CLOCK_S:
                self.time_origin_s = target_s - self.engine.time
        # Step in whole publish periods on a grid from the origin, so that the states of a
        # re-simulation land on the same stamps however the clock messages happen to arrive.
        due = int(math.floor((target_s - self.time_origin_s) / self.engine.timestep + 1e-6)) - self.steps_done
        if due * self.engine.timestep > self.max_clock_jump_s and not self.replay_origin_fixed:
            # Stepping the whole gap would block this node for as long as it takes (hours for a
            # corrupt clock): the jump is not simulated, the simulation goes on from the new time.
            self.time_origin_s = target_s - self.engine.time
            self.reject(f"/clock jumped {due * self.engine.timestep:.3f} s ahead of the simulation (more than "
                        f"max_clock_jump_s {self.max_clock_jump_s:g} s): the gap is skipped, not simulated", [])
            return
        while due >= self.steps_per_publish:
            self.advance(self.steps_per_publish)
            self.publish_outputs()
            due -= self.steps_per_publish
        self.maybe_checkpoint()

    def on_tick(self) -> None:
        if self.holding_for_resume():
            return
        wall_s = time.monotonic()
        due = int((wall_s - self.wall_start_s) / self.engine.timestep) - self.steps_done - self.steps_behind
        steps = min(due, self.max_steps_per_tick)
        if due > steps:  # cannot keep up: let the simulation run slower than real time
            self.steps_behind += due - steps
        # Told once per slow spell, with the factor reached, not per tick: an rclpy logger call costs
        # a caller lookup every time, throttled or not, and a late tick has no time to spare.
        pace = self.pace.update(wall_s, self.engine.time, due > steps)
        if pace is not None:
            self.report_pace(pace)
        if steps > 0:
            # States every publish period of simulated time, also when a late tick catches up many
            # steps: one state per tick fell to a few per second on a starved machine, and the
            # stiffness controller then took the physics for silent.
            while steps > 2 * self.steps_per_publish:
                self.advance(self.steps_per_publish)
                self.publish_outputs()
                steps -= self.steps_per_publish
            self.advance(steps)
            self.publish_outputs()
            self.maybe_checkpoint()

    steps_done = 0

    def report_pace(self, pace: PaceReport) -> None:
        if pace.behind:
            self.event(AssemblyEvent.KIND_BEHIND_REAL_TIME,
                       f"physics cannot keep real time: it reaches {pace.real_time_factor:.2f} of real time over "
                       f"{pace.window_s:.1f} s ({self.steps_behind} steps behind so far; the simulation runs slower "
                       "than the wall clock)", [], value=pace.real_time_factor)
        else:
            self.get_logger().info(f"physics keeps real time again after a slow spell of {pace.window_s:.1f} s "
                                   f"({self.steps_behind} steps behind in all)")

    def advance(self, steps: int) -> None:
        """Step the engine ``steps`` times, applying the held wrenches; rollbacks become events."""
        for _ in range(steps):
            self.apply_replay_inputs()
            self.apply_wrenches()
            result = self.engine.step(1)
            self.steps_done += 1
            if self.engine.mode == "geometric":
                self.report_interference()
            if result.rolled_back:
                self.event(AssemblyEvent.KIND_ROLLBACK, f"rolled back: {result.message}", list(result.parts))
                for part in result.parts:
                    self.wrenches.pop(part, None)
                    self.springs.pop(part, None)

    def report_interference(self) -> None:
        """An interference event for each pair whose contact episode the last step began: the hand asked
        for a pose inside another part. Value: the depth [m] of the pose the hand asks for (at least that
        of the step the engine stopped)."""
        blocked = getattr(self.engine, "blocked", None)  # not isinstance(InterferenceReporting): 30 us a step
        if blocked is None:
            return
        reporter = cast(InterferenceReporting, self.engine)
        for start in self.interference_episodes.update(self.engine.time, blocked()):
            depth_m = start.depth_m
            target = self.geometric_targets.get(start.part)
            if target is not None:
                depth_m = max(depth_m, reporter.penetration(start.part, target[0], target[1].as_quat()).get(start.other, 0.0))
            self.event(AssemblyEvent.KIND_INTERFERENCE,
                       f"interference: the hand asks {start.part!r} {1e3 * depth_m:.2f} mm into {start.other!r}; "
                       "it stops at contact", [start.part, start.other], value=depth_m)

    def apply_replay_inputs(self) -> None:
        """Feed the recorded inputs whose time has come, in their recorded order."""
        now_s = self.time_origin_s + self.engine.time + 1e-9
        while self.replay and self.replay[0][0] <= now_s:
            _, message = self.replay.popleft()
            if isinstance(message, JointSpecArray):
                self.on_joint_specs(message)
            elif isinstance(message, HandSpring):
                self.handle_spring(message)
            else:
                self.handle_wrench(message)

    def apply_springs(self) -> None:
        """Evaluate the held springs on the parts' state now (docs/stiffness.md, the loop)."""
        now_s = self.engine.time
        for part, (spring, received_s) in list(self.springs.items()):
            age_s = now_s - received_s
            if age_s > self.spring_timeout_s:
                del self.springs[part]
                self.get_logger().warning(f"hand spring on {part!r} older than spring_timeout_s "
                                          f"{self.spring_timeout_s:g} s: no hand force", throttle_duration_sec=5.0)
                continue
            # Time since the hand pose it was computed for: by its stamp when that is on this clock
            # (it then covers the transport delay too), else since it arrived.
            elapsed_s = self.time_origin_s + now_s - spring.stamp_s
            if not (0.0 <= elapsed_s <= self.spring_timeout_s):
                elapsed_s = age_s
            if self.engine.mode == "geometric":
                target_m, target_rotation = spring_target(spring, elapsed_s, self.spring_extrapolate)
                self.geometric_targets = {part: (target_m, target_rotation)}
                com2world = self.engine.com2world(part)
                fraction = min(1.0, self.engine.timestep / self.geometric_time_constant_s)
                rotation_to_goal = (target_rotation * Rotation.from_matrix(com2world[:3, :3]).inv()).as_rotvec()
                self.engine.command_displacement(part, fraction * (target_m - com2world[:3, 3]), fraction * rotation_to_goal)
                continue
            position_m, quaternion_xyzw, linear_m_s, angular_rad_s = self.engine.com_state(part)
            force_n, torque_nm = spring_wrench(spring, elapsed_s, position_m, quaternion_xyzw,
                                               linear_m_s, angular_rad_s, self.spring_extrapolate)
            self.engine.apply_wrench(part, force_n, torque_nm)

    def apply_wrenches(self) -> None:
        if self.spring_seen:
            self.apply_springs()
            return
        now_s = self.engine.time
        for part, (force_n, torque_nm, received_s) in list(self.wrenches.items()):
            if now_s - received_s > self.wrench_timeout_s:
                del self.wrenches[part]
                continue
            if self.engine.mode == "geometric":
                goal = self.geometric_goals.get(part)
                if goal is None:
                    continue
                self.geometric_targets = {part: goal}
                com2world = self.engine.com2world(part)
                fraction = min(1.0, self.engine.timestep / self.geometric_time_constant_s)
                rotation_to_goal = (goal[1] * Rotation.from_matrix(com2world[:3, :3]).inv()).as_rotvec()
                self.engine.command_displacement(part, fraction * (goal[0] - com2world[:3, 3]),
                                                 fraction * rotation_to_goal)
            else:
                self.engine.apply_wrench_com(part, force_n, torque_nm)

    # --- outputs -----------------------------------------------------------------------------
    def publish_outputs(self) -> None:
        stamp = seconds_to_time(self.time_origin_s + self.engine.time)
        outputs = self.engine.part_outputs()
        self.state_publisher.publish(self.states_message(stamp, outputs))
        self.last_states_stamp = stamp
        contacts = self.engine.contacts()
        if contacts.changed:
            self.contact_publisher.publish(self.contact_message(contacts.records, stamp))
        if self.clock_publisher is not None:
            self.clock_publisher.publish(Clock(clock=stamp))
        if self.engine.time - self.last_markers_s >= self.markers_period_s:
            self.last_markers_s = self.engine.time
            self.marker_publisher.publish(self.markers(stamp, contacts.records, outputs))

    def states_message(self, stamp: Time, outputs: PartOutputs) -> PartStateArray:
        """Every part's state from the engine's batched outputs (its frames converted once per part)."""
        states = PartStateArray()
        states.header.stamp, states.header.frame_id = stamp, SCENE_FRAME
        # Python floats from one tolist() each, not a float() per component
        rows = zip(outputs.names, outputs.part_positions_m.tolist(), outputs.quaternions_xyzw.tolist(),
                   outputs.com_positions_m.tolist(), outputs.linear_m_s.tolist(), outputs.angular_rad_s.tolist(),
                   outputs.fixed, outputs.constrained)
        parts = states.parts
        for name, (x, y, z), (qx, qy, qz, qw), (cx, cy, cz), (vx, vy, vz), (wx, wy, wz), fixed, constrained in rows:
            # PartState.pose is the part frame (that of its mesh and features); com is the COM.
            parts.append(PartState(
                name=name, pose=Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)),
                twist=Twist(linear=Vector3(x=vx, y=vy, z=vz), angular=Vector3(x=wx, y=wy, z=wz)),
                com=Point(x=cx, y=cy, z=cz), fixed=fixed, constrained=constrained,
                grasped=name in self.wrenches or name in self.springs))
        return states

    @staticmethod
    def contact_message(records, stamp: Time) -> ContactConstraintArray:
        message = ContactConstraintArray()
        message.header.stamp, message.header.frame_id = stamp, SCENE_FRAME
        for r in records:
            message.contacts.append(ContactConstraint(
                id=r.id, master=r.master, slave=r.slave, type=r.type, position=array_to_point(r.position_m),
                edge_master=array_to_vector3(r.edge_master), edge_slave=array_to_vector3(r.edge_slave),
                normal=array_to_vector3(r.normal), restitution=float(r.restitution), friction_model=r.friction_model,
                friction_coefficient=float(min(r.friction_coefficient, 1e300)), penetration_m=float(r.penetration_m),
                normal_force_n=float(r.normal_force_n)))
        return message

    def markers(self, stamp: Time, contact_records, outputs: PartOutputs) -> MarkerArray:
        markers = MarkerArray()
        lifetime = Duration(sec=1)

        def marker(namespace: str, marker_id: int, kind: int, rgba) -> Marker:
            m = Marker(ns=namespace, id=marker_id, type=kind, action=Marker.ADD, lifetime=lifetime)
            m.header.stamp, m.header.frame_id = stamp, SCENE_FRAME
            m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
            m.pose.orientation.w = 1.0
            return m

        frames = {name: (position, quaternion) for name, position, quaternion
                  in zip(outputs.names, outputs.part_positions_m, outputs.quaternions_xyzw)}
        for index, part in enumerate(self.scene.parts):
            m = marker("parts", index, Marker.MESH_RESOURCE, part.spec.color_rgba)
            m.pose = arrays_to_pose(*frames[part.name])
            m.mesh_resource = self.mesh_uris[part.name]
            m.scale.x = m.scale.y = m.scale.z = float(part.spec.mesh_scale)
            markers.markers.append(m)
        for index, joint in enumerate(self.engine.joints.values()):
            direction = joint.axis_direction if joint.axis_direction is not None else joint.plane_normal
            origin = next((v for v in (joint.axis_point_m, joint.center_m, joint.plane_point_m) if v is not None),
                          self.engine.com2world(joint.child)[:3, 3])
            m = marker("joints", index, Marker.ARROW if direction is not None else Marker.SPHERE, (0.1, 0.9, 0.2, 1.0))
            if direction is not None:
                m.points = [array_to_point(origin), array_to_point(origin + 0.05 * direction)]
                m.scale.x, m.scale.y, m.scale.z = 0.002, 0.004, 0.006
            else:
                m.pose.position = array_to_point(origin)
                m.scale.x = m.scale.y = m.scale.z = 0.006
            markers.markers.append(m)
        contacts = marker("contacts", 0, Marker.SPHERE_LIST, (1.0, 0.2, 0.2, 1.0))
        contacts.points = [array_to_point(r.position_m) for r in contact_records]
        contacts.scale.x = contacts.scale.y = contacts.scale.z = 0.002
        contacts.action = Marker.ADD if contacts.points else Marker.DELETE
        markers.markers.append(contacts)
        spring = marker("drag_spring", 0, Marker.LINE_LIST, (1.0, 0.8, 0.1, 1.0))
        spring.scale.x = 0.001
        for part, (force_n, _, _) in self.wrenches.items():
            com2world = self.engine.com2world(part)
            start = com2world[:3, 3]
            end = start + com2world[:3, :3] @ force_n / self.geometric_stiffness[0]
            spring.points += [array_to_point(start), array_to_point(end)]
        for part, (held, _) in self.springs.items():  # from the COM to the spring's target
            spring.points += [array_to_point(self.engine.com2world(part)[:3, 3]), array_to_point(held.target_position_m)]
        spring.action = Marker.ADD if spring.points else Marker.DELETE
        markers.markers.append(spring)
        return markers

    def event(self, kind: int, message: str, parts: list[str], value: float = math.nan) -> None:
        event = AssemblyEvent(kind=kind, source=self.get_name(), parts=parts, value=float(value), message=message)
        event.header.stamp, event.header.frame_id = seconds_to_time(self.time_origin_s + self.engine.time), SCENE_FRAME
        self.event_publisher.publish(event)
        # One call site per severity: rclpy refuses a second severity at the same line (ValueError).
        if kind in (AssemblyEvent.KIND_ROLLBACK, AssemblyEvent.KIND_BEHIND_REAL_TIME, AssemblyEvent.KIND_INTERFERENCE):
            self.get_logger().warning(message)
        else:
            self.get_logger().error(message)

    def reject(self, message: str, parts: list[str]) -> None:
        self.event(AssemblyEvent.KIND_REJECTED_INPUT, f"rejected: {message}", parts)

    def destroy_node(self) -> None:
        self.engine.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: PhysicsNode(), args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
