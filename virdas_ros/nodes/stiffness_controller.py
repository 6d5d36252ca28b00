"""Stiffness controller node: hand pose and grasp to a wrench on the held part (variable-stiffness spring); see docs/stiffness-node.md."""

from __future__ import annotations

import collections
import dataclasses
import math
import sys
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from virdas_msgs.msg import AssemblyEvent, GraspState, HandSpring, JointSpecArray, PartStateArray
from virdas_msgs.msg import StiffnessState as StiffnessStateMsg
from virdas_ros.core.errors import InputError, StiffnessError, VirdasError
from virdas_ros.core.experience import ExperienceTable, default_table_path
from virdas_ros.core.grasp_selection import (
    GraspCandidate,
    JointGeometry,
    part_motion,
    select_grasp_part,
    wrench_world_to_part,
)
from virdas_ros.core.stiffness import (
    ExperienceUpdated,
    HardToAssemble,
    StiffnessConfig,
    StiffnessController,
    StiffnessState,
    WrongDirection,
)
from virdas_ros.physics.scene_loader import load_scene
from virdas_ros.ros.conversions import (
    array_to_point, array_to_quaternion, array_to_vector3, arrays_to_pose, arrays_to_wrench, point_to_array,
    pose_to_arrays,
)
from virdas_ros.ros.lockstep import LockstepAcknowledger
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.subscriptions import MAX_TAKEN, take_waiting
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS,
    EVENT_QOS,
    GLOVE_GRASP,
    HAND_POSE,
    HAND_SPRING,
    HAND_WRENCH,
    JOINT_SPECS,
    LATCHED_QOS,
    PART_STATES,
    SCENE_FRAME,
    STIFFNESS_STATE,
    STREAM_QOS,
)
from virdas_ros.ros.log_gate import log_due

BAND_CODES = {
    "not_evaluated": StiffnessStateMsg.BAND_NOT_EVALUATED, "below": StiffnessStateMsg.BAND_BELOW,
    "in": StiffnessStateMsg.BAND_IN, "above": StiffnessStateMsg.BAND_ABOVE,
    "wrong_direction": StiffnessStateMsg.BAND_WRONG_DIRECTION,
}
DEFAULT_TIMESTEP_S = 0.001


@dataclass(frozen=True)
class PartInfo:
    """What the scene says about a part: mass [kg], inertia (3, 3) [kg m^2], maximum assembly force [N] (None: none)."""

    mass_kg: float
    inertia_kgm2: np.ndarray
    max_force_n: float | None
    fixed: bool


@dataclass(frozen=True)
class PartSample:
    """The latest valid state of a part: part frame (position, quat xyzw), COM [m], twist (6,) (omega, v), flags."""

    position_m: np.ndarray
    quat_xyzw: np.ndarray
    com_m: np.ndarray
    twist: np.ndarray
    fixed: bool
    in_contact: bool
    stamp: object = None  # builtin_interfaces/Time of the PartStateArray it came in


def stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class StiffnessControllerNode(Node):
    """Subscribes hand pose, grasp, part states, joint specs; publishes the hand wrench, stiffness state, events."""

    def __init__(self, *, context=None, node_name: str = "stiffness_controller", **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        scene_path = self._param("scene", "", "path of the scene YAML file (required)")
        if not scene_path:
            raise InputError("parameter scene is required: give the scene file, e.g. -p scene:=scenes/peg_in_hole.yaml")
        scene = load_scene(scene_path)
        self.table_path = Path(self._param("experience_table", str(default_table_path()),
                                           "path of the experience stiffness table (JSON); written on release and shutdown"))
        self.grasp_radius_m = self._positive("grasp_radius_m", 0.05,
                                             "on grasp onset, pick the movable part whose COM is nearest the hand within this radius [m]")
        self.tracker_timeout_s = self._positive("tracker_timeout_s", 0.25,
                                                "release the part when no valid hand pose arrived for this long [s, node clock]")
        self.max_stamp_jump_s = self._positive(
            "max_stamp_jump_s", 1.0, "while a part is held, a hand pose stamped more than this ahead of the previous "
            "one, beyond the time that passed between them, is an outlier and rejected, as one that goes back is [s]; "
            "after tracker_timeout_s without a valid pose any stamp starts a new time base")
        self.timestep_s = self._positive("timestep_s", scene.spec.timestep_s or DEFAULT_TIMESTEP_S,
                                         "physics step the wrench acts over [s]; default the scene's timestep_s")
        self.frame_id = self._param("frame_id", SCENE_FRAME, "scene frame: hand poses must be in it, outputs are stamped with it")
        self.newest_pose_only = bool(self._param(
            "newest_pose_only", True, "take every hand pose waiting and act on the newest (one wrench); false: one "
            "update and wrench per pose, in order (a recording replayed on one executor with the physics)"))
        self.parts = {part.name: PartInfo(part.mass_kg, np.asarray(part.inertia_kg_m2), part.spec.max_assembly_force_n,
                                          part.spec.fixed) for part in scene.parts}
        self.table, self.table_warnings = ExperienceTable.load(self.table_path)
        for warning in self.table_warnings:
            self.get_logger().warning(warning)
        loop_delay_s = float(self._param(
            "loop_delay_s", 0.02, "transport delay of the hand-part loop [s]: part-state age plus message latency; "
            "the stability clamp keeps the coupling stable for it (0: the loop runs in step with the physics)"))
        if not (math.isfinite(loop_delay_s) and loop_delay_s >= 0.0):
            raise InputError(f"parameter loop_delay_s must be >= 0, got {loop_delay_s}")
        self.loop_delay_s = loop_delay_s
        self.measure_loop_delay = bool(self._param(
            "measure_loop_delay", True, "clamp for the measured loop delay (part-state age plus interval) when it "
            "exceeds loop_delay_s"))
        self.part_state_timeout_s = self._positive(
            "part_state_timeout_s", 0.25, "part states older than this mean the physics is silent (killed, "
            "restarting, cut off) [s]: until they return, the stiffnesses and the loop-delay estimate are held "
            "(no tuning, no clamp for the outage) and the spring pulls toward the last state heard")
        self.slow_loop_warning_s = self._positive(
            "slow_loop_warning_s", 0.1, "warn when the measured loop delay exceeds this while the stability clamp "
            "softens the held part's spring [s]: the physics is starved of CPU or its states come too rarely")
        self.part_states_received_s: float | None = None
        self.physics_silent = False
        self.loop_too_slow = False  # the measured delay is above slow_loop_warning_s and the clamp is softening
        self.delay_at_last_state_s = self.loop_delay_s
        self.part_state_interval_s = 0.01
        self.delay_estimates: collections.deque[tuple[float, float]] = collections.deque()
        self.gravity_compensation = bool(self._param(
            "gravity_compensation", True, "add the held part's weight to the wrench, as a hand that carries it would"))
        self.gravity_m_s2 = np.asarray(scene.spec.gravity_m_s2, dtype=float)
        damping_ratio = float(self._param("damping_ratio", 0.7, "zeta of the coupling damping D = 2 zeta sqrt(C m); "
                                          "0 for a pure spring"))
        self.mode = self._param("mode", "physical", "physical: the spring pulls the part (tuned, damped, clamped); "
                                "geometric: F = Cf P0, Cf fixed, the physics moves the part by F / Cf = P0")
        if self.mode not in ("physical", "geometric"):
            raise InputError(f"parameter mode must be physical or geometric, got {self.mode!r}")
        self.spring_in_physics = bool(self._param(
            "spring_in_physics", True, "publish the spring on /hand/spring for the physics to evaluate at every step "
            "(the clamp then covers the physics step only); false: the physics applies /hand/wrench as held, and "
            "the clamp also covers the loop delay"))
        config = StiffnessConfig(timestep_s=self.timestep_s, loop_delay_s=loop_delay_s, damping_ratio=damping_ratio,
                                 spring_in_physics=self.spring_in_physics)
        if self.mode == "geometric":
            # No dynamics: the physics moves the part to the spring's target pose, so no tuning,
            # no damping, no clamp and no weight.
            config = dataclasses.replace(config, damping_ratio=0.0, tuning_enabled=False, clamp_enabled=False)
            self.gravity_compensation = False
            self.measure_loop_delay = False
        self.part_at_grasp: tuple[np.ndarray, np.ndarray] | None = None
        self.hand_poses_received = 0
        self.hand_poses_superseded = 0  # taken, but a newer pose was already waiting: no update from them
        self.controller = StiffnessController(self.table, config)
        self.tuning_enabled = config.tuning_enabled

        self.part_states: dict[str, PartSample] = {}
        self.joints: list[JointGeometry] = []
        self.hand: tuple[np.ndarray, np.ndarray] | None = None
        self.hand_stamp_s = -math.inf
        self.hand_received_ns: int | None = None
        self.glove_grasping = False
        self.grasp_pending = False
        self.held: str | None = None
        self.hand_at_grasp_m = np.zeros(3)
        self.rejected_count = 0
        self._reported: set[str] = set()
        self._destroyed = False

        self.wrench_publisher = self.create_publisher(WrenchStamped, HAND_WRENCH, STREAM_QOS)
        self.spring_publisher = self.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
        self.state_publisher = self.create_publisher(StiffnessStateMsg, STIFFNESS_STATE, STREAM_QOS)
        # Events as every events publisher should offer them (transient local, deep): a recorder that met
        # the constraint manager's first subscribes transient local, and a volatile publisher is then unheard.
        self.event_publisher = self.create_publisher(AssemblyEvent, ASSEMBLY_EVENTS, EVENT_QOS)
        self._hand_subscription = self.create_subscription(PoseStamped, HAND_POSE, self._on_hand_pose, STREAM_QOS)
        self._grasp_subscription = self.create_subscription(GraspState, GLOVE_GRASP, self._on_grasp, STREAM_QOS)
        # Taken before each hand pose and glove sample on simulated time (docs/simulated-time.md).
        self._state_subscriptions = (
            (self.create_subscription(PartStateArray, PART_STATES, self._on_part_states, STREAM_QOS), self._on_part_states),
            (self.create_subscription(JointSpecArray, JOINT_SPECS, self._on_joint_specs, LATCHED_QOS), self._on_joint_specs))
        self._lockstep = (LockstepAcknowledger(self, [self._hand_subscription.topic_name,
                                                      self._grasp_subscription.topic_name])
                          if self.get_parameter("use_sim_time").value else None)
        self.create_timer(self.tracker_timeout_s / 4.0, self._on_timer)
        self.get_logger().info(f"scene {scene.spec.name!r} ({len(self.parts)} parts), step {self.timestep_s:g} s, "
                               f"table {self.table_path}")

    # -- parameters ----------------------------------------------------------------------

    def _param(self, name: str, default, description: str):
        return self.declare_parameter(name, default, ParameterDescriptor(description=description)).value

    def _positive(self, name: str, default: float, description: str) -> float:
        value = float(self._param(name, float(default), description))
        if not (math.isfinite(value) and value > 0.0):
            raise InputError(f"parameter {name} must be finite and > 0, got {value}")
        return value

    # -- inputs --------------------------------------------------------------------------

    def _now_s(self) -> float:
        """The node's clock [s]: simulated time on a lockstep replay, so that a replay does not depend on the machine."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _take_states_sent_before(self) -> None:
        """On simulated time, take the part states and joint specs already waiting before acting on an input:
        they were sent before it, whichever the executor would serve first."""
        if self._lockstep is not None:
            for subscription, handle in self._state_subscriptions:
                for waiting in take_waiting(subscription):
                    handle(waiting)

    def _on_hand_pose(self, message: PoseStamped) -> None:
        """Take every hand pose already waiting too and act on the newest: behind a fast tracker
        (1 kHz) one update and wrench per pose would fall behind, and a wrench computed from a pose
        a second old drives the part unstably. The older ones are checked and recorded, no more."""
        self._take_states_sent_before()
        for waiting in take_waiting(self._hand_subscription, MAX_TAKEN if self.newest_pose_only else 0):
            self._hand_pose(message, newest=False)
            message = waiting
        try:
            self._hand_pose(message, newest=True)
        finally:
            if self._lockstep is not None:
                self._lockstep.ack(self._hand_subscription.topic_name, message.header.stamp)

    def _hand_pose(self, message: PoseStamped, newest: bool) -> None:
        self.hand_poses_received += 1
        stamp = message.header.stamp
        try:
            if message.header.frame_id not in ("", self.frame_id):
                raise InputError(f"hand pose is in frame {message.header.frame_id!r}, expected {self.frame_id!r}")
            hand = pose_to_arrays(message.pose, "hand pose")
            new_time_base = self._check_stamp(stamp_s(stamp))
        except InputError as error:
            self._reject(f"rejected hand pose: {error}; no force from it", stamp, throttle_s=0.5)
            if newest:
                self._publish_zero_wrench(stamp)
            return
        if new_time_base and self.held is not None:
            # The spring's time runs on the old base: end this grasp, and take the part again
            # (the glove still closed) on the new one.
            self._release("the tracker's stamps start a new time base", stamp, publish_wrench=False)  # this pose's wrench follows
            self.grasp_pending = self.glove_grasping
        self.hand, self.hand_stamp_s = hand, stamp_s(stamp)
        self.hand_received_ns = self.get_clock().now().nanoseconds
        if not newest:
            self.hand_poses_superseded += 1
            return
        if self.grasp_pending:
            self._try_grasp(stamp)
            self._publish_zero_wrench(stamp)  # the spring is unstretched at the grasp
        elif self.held is not None:
            self._update(stamp)
        else:
            self._publish_zero_wrench(stamp)

    def _check_stamp(self, new_stamp_s: float) -> bool:
        """InputError for a stamp that goes back or leaps ahead of the previous valid pose's;
        True for one that does so after ``tracker_timeout_s`` without a valid pose (a new time base).

        Accepted, one far-future stamp made every later pose "not after the previous time", and
        since those still counted as heard the tracker timeout never fired: the held part got a
        zero wrench until the glove opened. Only valid poses count as heard now, and after
        ``tracker_timeout_s`` without one any stamp starts a new time base (a tracker restarted
        with another clock, a recording looped). Checked only while a part is held: the stamps
        matter to the spring's time, which runs only during a grasp.
        """
        if self.hand_received_ns is None or self.held is None:
            return False  # no spring running on the old time base: any stamp is fine (a looped recording)
        elapsed_s = (self.get_clock().now().nanoseconds - self.hand_received_ns) * 1e-9
        backwards = new_stamp_s <= self.hand_stamp_s
        leaping = new_stamp_s - self.hand_stamp_s - max(elapsed_s, 0.0) > self.max_stamp_jump_s
        if elapsed_s > self.tracker_timeout_s:
            return backwards or leaping
        if backwards:
            raise InputError(f"stamp {new_stamp_s:.6f} s is not after the previous time {self.hand_stamp_s:.6f} s")
        if leaping:
            raise InputError(f"stamp {new_stamp_s:.6f} s leaps {new_stamp_s - self.hand_stamp_s:.3f} s ahead of the "
                             f"previous pose, {elapsed_s:.3f} s after it (more than max_stamp_jump_s "
                             f"{self.max_stamp_jump_s:g} s beyond)")
        return False

    def _on_grasp(self, message: GraspState) -> None:
        self._take_states_sent_before()
        try:
            self._grasp(message)
        finally:
            if self._lockstep is not None:
                self._lockstep.ack(self._grasp_subscription.topic_name, message.header.stamp)

    def _grasp(self, message: GraspState) -> None:
        grasping = bool(message.grasping)
        if grasping and not self.glove_grasping:
            self.grasp_pending = True
            if self._tracker_alive():
                self._try_grasp(message.header.stamp)
        elif not grasping and self.glove_grasping:
            self.grasp_pending = False
            if self.held is not None:
                self._release("the glove opened", self._stamp_or_now(message.header.stamp))
        self.glove_grasping = grasping

    def _on_part_states(self, message: PartStateArray) -> None:
        now_s = self._now_s()
        if self.part_states_received_s is not None:
            interval_s = now_s - self.part_states_received_s
            if interval_s <= self.part_state_timeout_s:  # an outage is not the states' rate
                self.part_state_interval_s = 0.9 * self.part_state_interval_s + 0.1 * interval_s
        self.part_states_received_s = now_s
        self.delay_at_last_state_s = self.delay_estimates[0][1] if self.delay_estimates else self.loop_delay_s
        if self.physics_silent:
            self.physics_silent = False
            self.get_logger().info("part states are back: stiffness tuning and the delay estimate resume")
        for state in message.parts:
            if state.name not in self.parts:
                self._reject_once(f"unknown:{state.name}", f"part state for unknown part {state.name!r} ignored; "
                                  f"the scene has {', '.join(sorted(self.parts))}", message.header.stamp)
                continue
            try:
                position_m, quat_xyzw = pose_to_arrays(state.pose, f"part {state.name!r} pose")
                com_m = point_to_array(state.com)
                twist = np.array([state.twist.angular.x, state.twist.angular.y, state.twist.angular.z,
                                  state.twist.linear.x, state.twist.linear.y, state.twist.linear.z])  # (omega, v)
                if not (np.all(np.isfinite(com_m)) and np.all(np.isfinite(twist))):
                    raise InputError(f"part {state.name!r}: non-finite com {com_m.tolist()} or twist {twist.tolist()}")
            except InputError as error:
                self._reject_once(f"bad:{state.name}", f"rejected part state: {error}; keeping the previous one",
                                  message.header.stamp)
                continue
            self.part_states[state.name] = PartSample(position_m, quat_xyzw, com_m, twist, bool(state.fixed),
                                                      bool(state.constrained), message.header.stamp)

    def _on_joint_specs(self, message: JointSpecArray) -> None:
        joints = []
        for spec in message.joints:
            unknown = [name for name in (spec.parent, spec.child) if name != "world" and name not in self.parts]
            if unknown:
                self._reject(f"joint {spec.name!r} names unknown part(s) {unknown}; ignored", message.header.stamp)
                continue
            joints.append(JointGeometry(spec.name, spec.type, spec.parent, spec.child,
                                        point_to_array(spec.axis_point), point_to_array(spec.axis_direction),
                                        point_to_array(spec.plane_point), point_to_array(spec.plane_normal),
                                        point_to_array(spec.center)))
        self.joints = joints
        self.get_logger().info(f"{len(joints)} joint(s): {', '.join(f'{j.name} ({j.type})' for j in joints) or 'none'}")

    def _on_timer(self) -> None:
        if self.held is not None and not self._tracker_alive():
            silent_s = (self.get_clock().now().nanoseconds - (self.hand_received_ns or 0)) * 1e-9
            self._release(f"the tracker has been silent for {silent_s:.3f} s (> {self.tracker_timeout_s:g} s)",
                          self.get_clock().now().to_msg())
            # The glove still holds: grasp again at the next valid hand pose (a dropout, e.g. a
            # cut network link, must not end the grasp for good while the hand stays closed).
            self.grasp_pending = self.glove_grasping

    # -- grasp, update, release ----------------------------------------------------------

    def _tracker_alive(self) -> bool:
        if self.hand_received_ns is None:
            return False
        if (self.get_clock().now().nanoseconds - self.hand_received_ns) * 1e-9 <= self.tracker_timeout_s:
            return True
        # A pose waiting to be taken is not a silent tracker: on a busy single-threaded executor
        # (the composed graph on a loaded machine) the timer can run before the poses behind it.
        return self._hand_pose_waiting()

    def _hand_pose_waiting(self) -> bool:
        """Whether a hand pose has arrived that no callback has taken yet (nothing is taken here)."""
        wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, self.context.handle)
        with self._hand_subscription.handle:
            wait_set.clear_entities()
            wait_set.add_subscription(self._hand_subscription.handle)
            wait_set.wait(0)
            return self._hand_subscription.handle.pointer in wait_set.get_ready_entities("subscription")

    def _try_grasp(self, stamp) -> None:
        if not self.part_states:
            # Nothing known yet (a controller restarted while the glove is closed hears the glove
            # before the physics): the grasp waits for the part states instead of being refused.
            self.grasp_pending = True
            if log_due(self, "grasp_waits", 1.0):
                self.get_logger().info("grasp waits for the first part states")
            return
        self.grasp_pending = False
        hand_position_m, _ = self.hand
        candidates = [GraspCandidate(name, sample.com_m, sample.fixed or self.parts[name].fixed)
                      for name, sample in self.part_states.items()]
        choice = select_grasp_part(hand_position_m, candidates, self.grasp_radius_m)
        if not choice.success:
            nearest = (f"nearest movable part {choice.nearest_name!r} is {choice.nearest_distance_m:.3f} m away"
                       if choice.nearest_name else "no movable part state received yet")
            self._reject(f"grasp at hand position {np.round(hand_position_m, 4).tolist()} m ignored: no part within "
                         f"{self.grasp_radius_m:g} m ({nearest})", stamp)
            return
        name, info, sample = choice.part_name, self.parts[choice.part_name], self.part_states[choice.part_name]
        motion = self._motion(name, sample)
        try:
            state = self.controller.grasp(name, info.mass_kg, info.inertia_kgm2, (sample.com_m, sample.quat_xyzw),
                                          self.hand, motion.constrained, self.hand_stamp_s, info.max_force_n)
        except VirdasError as error:
            self._reject(f"grasp of {name!r} refused: {error}", stamp)
            return
        self.held, self.hand_at_grasp_m = name, hand_position_m.copy()
        self.part_at_grasp = (sample.com_m.copy(), sample.quat_xyzw.copy())
        self._event(AssemblyEvent.KIND_GRASPED, stamp, f"grasped {name!r} ({choice.distance_m:.3f} m from the hand, "
                    f"{'constrained' if motion.constrained else 'free'} space)", name, pose=sample)
        self.get_logger().info(f"grasped {name!r}: Cf {state.force_stiffness_used_n_per_m:.4g} N/m "
                               f"({state.force_source}), Cs {state.torque_stiffness_used_nm_per_rad:.4g} N m/rad")
        self._publish_state(stamp, state, np.zeros(3), np.zeros(3))
        # The spring unstretched at the grasp: the part is held (and carried) from this pose on.
        carried_n = -info.mass_kg * self.gravity_m_s2 if self.gravity_compensation else np.zeros(3)
        at_grasp = types.SimpleNamespace(state=state, target_position_m=sample.com_m, target_quat_xyzw=sample.quat_xyzw,
                                         hand_velocity_m_s=np.zeros(3), hand_angular_velocity_rad_s=np.zeros(3))
        self._publish_spring(stamp, name, at_grasp, carried_n, sample)

    def _motion(self, name: str, sample: PartSample):
        grounded = {n for n, info in self.parts.items() if info.fixed}
        grounded |= {n for n, s in self.part_states.items() if s.fixed}
        poses = {n: (s.position_m, s.quat_xyzw) for n, s in self.part_states.items()}
        motion = part_motion(name, sample.com_m, self.joints, poses, grounded, sample.in_contact)
        if motion.warnings and log_due(self, "free_motion", 1.0):  # _motion runs on every update of a held part
            for warning in motion.warnings:
                self.get_logger().warning(f"free motion of {name!r} unknown: {warning}")
        return motion

    def measured_loop_delay_s(self) -> float:
        """The loop's transport delay as measured now [s]: the age of the part state in hand plus
        the part states' interval, never less than the ``loop_delay_s`` parameter; the largest of
        the last second's estimates, so that one fast update does not loosen the clamp."""
        now_s = self._now_s()
        age_s = self._part_state_age_s(now_s)
        if age_s > self.part_state_timeout_s:
            # The physics is silent, not slow: the estimate from when the last state came is held,
            # and the ages seen since then (up to the timeout) are dropped. Fed the outage's age,
            # the clamp took a held peg's spring from 10 N/m to 7e-4 N/m in the 2.5 s a killed
            # physics took to restart, and the resumed physics dropped the peg.
            self.delay_estimates = collections.deque([(self.part_states_received_s, self.delay_at_last_state_s)])
            return self.delay_at_last_state_s
        estimate_s = max(self.loop_delay_s, age_s + self.part_state_interval_s)
        # A monotonic queue: the window's maximum in amortized O(1), at 1 kHz of hand poses.
        while self.delay_estimates and self.delay_estimates[-1][1] <= estimate_s:
            self.delay_estimates.pop()
        self.delay_estimates.append((now_s, estimate_s))
        while self.delay_estimates[0][0] < now_s - 1.0:
            self.delay_estimates.popleft()
        return self.delay_estimates[0][1]

    def _update(self, stamp) -> None:
        name = self.held
        sample = self.part_states[name]
        motion = self._motion(name, sample)
        # The clamp must hold for the delay this graph really has (separate processes, a busy
        # machine), not only for the nominal one.
        silent = self._physics_silent()
        if self.measure_loop_delay or self.tuning_enabled:
            # No tuning from a part that is not being simulated: it would read a frozen part as one too stiff or too soft.
            self.controller.config = dataclasses.replace(
                self.controller.config, tuning_enabled=self.tuning_enabled and not silent,
                loop_delay_s=self.measured_loop_delay_s() if self.measure_loop_delay else self.controller.config.loop_delay_s)
        # Geometric mode measures the spring from the part's pose at the grasp: F = Cf P0 exactly.
        part_pose = self.part_at_grasp if self.mode == "geometric" else (sample.com_m, sample.quat_xyzw)
        twist = np.zeros(6) if self.mode == "geometric" else sample.twist
        try:
            command = self.controller.update(self.hand_stamp_s, self.hand, part_pose,
                                             twist, motion.constrained, motion.free_motion, name)
        except InputError as error:
            self._reject(f"rejected update of {name!r}: {error}; no force from it", stamp, throttle_s=0.5)
            self._publish_zero_wrench(stamp)
            return
        except StiffnessError as error:
            self.get_logger().error(f"stiffness controller failed for {name!r}: {error}")
            self._release(f"the controller failed ({error})", stamp, publish_wrench=False)
            self._publish_zero_wrench(stamp)
            return
        # The spring carries the assembly force; the hand also carries the part's weight.
        carried_n = -self.parts[name].mass_kg * self.gravity_m_s2 if self.gravity_compensation else np.zeros(3)
        self._publish_spring(stamp, name, command, carried_n, sample)
        wrench = WrenchStamped()
        wrench.header.stamp, wrench.header.frame_id = stamp, name
        wrench.wrench = arrays_to_wrench(*wrench_world_to_part(command.force_world_n + carried_n, command.torque_world_nm,
                                                               sample.quat_xyzw))
        self.wrench_publisher.publish(wrench)
        self._publish_state(stamp, command.state, command.force_world_n, command.torque_world_nm)
        for event in command.events:
            self._core_event(event, stamp, sample)
        if self.measure_loop_delay and not self.spring_in_physics:  # only a held wrench is clamped for the delay
            self._check_loop_speed(name, command.state)

    def _check_loop_speed(self, name: str, state) -> None:
        """Say so, once, when the measured loop delay has made the clamp soften the held part's
        spring, and again when that ends: a spring clamped for a slow loop is stable but soft, and
        with its weight carried a part then floats almost free (docs/reliability.md)."""
        delay_s = self.controller.config.loop_delay_s
        slow = delay_s > self.slow_loop_warning_s and state.force_clamp_active
        if slow and not self.loop_too_slow:
            self.get_logger().warning(
                f"the hand-part loop takes {1e3 * delay_s:.0f} ms (> {1e3 * self.slow_loop_warning_s:.0f} ms; the newest part "
                f"state is {1e3 * self._part_state_age_s(self._now_s()):.0f} ms old): the stability clamp holds {name!r} at "
                f"{state.force_stiffness_used_n_per_m:.3g} N/m, too soft to place it; give the physics a core of its "
                "own or a lower rate_hz")
        elif self.loop_too_slow and not slow:
            self.get_logger().info(f"the hand-part loop is back to {1e3 * delay_s:.0f} ms: {name!r} at "
                                   f"{state.force_stiffness_used_n_per_m:.3g} N/m")
        self.loop_too_slow = slow

    def _part_state_age_s(self, now_s: float) -> float:
        """How long ago the newest part state came [s, node clock]; 0 before the first."""
        return 0.0 if self.part_states_received_s is None else now_s - self.part_states_received_s

    def _physics_silent(self) -> bool:
        """Whether the newest part state is older than ``part_state_timeout_s``; logs the outage's start."""
        age_s = self._part_state_age_s(self._now_s())
        if age_s > self.part_state_timeout_s and not self.physics_silent:
            self.physics_silent = True
            self.get_logger().warning(f"no part state for {age_s:.3f} s (> {self.part_state_timeout_s:g} s): "
                                      f"holding the stiffness of {self.held!r} and the loop-delay estimate until they return")
        return self.physics_silent

    def _release(self, reason: str, stamp, publish_wrench: bool = True) -> None:
        name, self.held = self.held, None
        self.loop_too_slow = False
        self.controller.release()
        if publish_wrench:
            self._publish_zero_wrench(stamp)
        self._save_table()
        self._event(AssemblyEvent.KIND_UNGRASPED, stamp, f"released {name!r}: {reason}", name,
                    pose=self.part_states.get(name))
        self.get_logger().info(f"released {name!r}: {reason}")
        self._publish_state(stamp, None, np.zeros(3), np.zeros(3))

    def _save_table(self) -> None:
        try:
            self.table.save(self.table_path)
        except (OSError, ValueError) as error:
            self.get_logger().error(f"experience table not saved to {self.table_path}: {error}")

    # -- outputs -------------------------------------------------------------------------

    def _stamp_or_now(self, stamp):
        return stamp if (stamp.sec or stamp.nanosec) else self.get_clock().now().to_msg()

    def _publish_spring(self, stamp, name: str, command, carried_n: np.ndarray, sample: PartSample) -> None:
        """The spring of this update, for the physics to evaluate at every step (published before the wrench)."""
        if not self.spring_in_physics:
            return
        state = command.state
        spring = HandSpring()
        spring.header.stamp, spring.header.frame_id = stamp, self.frame_id
        spring.part = name
        spring.target_position = array_to_point(command.target_position_m)
        spring.target_orientation = array_to_quaternion(command.target_quat_xyzw)
        spring.force_stiffness_n_per_m = float(state.force_stiffness_used_n_per_m)
        spring.torque_stiffness_nm_per_rad = float(state.torque_stiffness_used_nm_per_rad)
        spring.force_damping_n_s_per_m = float(state.force_damping_n_s_per_m)
        spring.torque_damping_nm_s_per_rad = float(state.torque_damping_nm_s_per_rad)
        spring.hand_linear_velocity = array_to_vector3(command.hand_velocity_m_s)
        spring.hand_angular_velocity = array_to_vector3(command.hand_angular_velocity_rad_s)
        spring.carried_force = array_to_vector3(carried_n)
        spring.geometric = self.mode == "geometric"
        if sample.stamp is not None:
            spring.part_state_stamp = sample.stamp
        spring.part_com = array_to_point(sample.com_m)
        spring.part_orientation = array_to_quaternion(sample.quat_xyzw)
        self.spring_publisher.publish(spring)

    def _publish_empty_spring(self, stamp) -> None:
        """Nothing held: the physics puts no hand force on any part."""
        if self.spring_in_physics:
            spring = HandSpring()
            spring.header.stamp, spring.header.frame_id = stamp, self.frame_id
            spring.target_orientation.w = 1.0
            self.spring_publisher.publish(spring)

    def _publish_zero_wrench(self, stamp) -> None:
        if self.held is None:
            self._publish_empty_spring(stamp)
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.header.frame_id = self.held or ""
        self.wrench_publisher.publish(wrench)

    def _publish_state(self, stamp, state: StiffnessState | None, force_world_n: np.ndarray,
                       torque_world_nm: np.ndarray) -> None:
        message = StiffnessStateMsg()
        message.header.stamp, message.header.frame_id = stamp, self.frame_id
        message.displacement_ratio = message.rotation_ratio = math.nan
        message.band = message.rotation_band = StiffnessStateMsg.BAND_NOT_EVALUATED
        if state is not None:
            info = self.parts[state.part_name]
            spring_force_n = state.force_stiffness_used_n_per_m * float(np.linalg.norm(state.elongation_world_m))
            message.part, message.grasped, message.constrained = state.part_name, True, state.constrained
            message.mass_class = int(self.table.scheme.class_index(info.mass_kg))
            message.force_stiffness_n_per_m = state.force_stiffness_used_n_per_m
            message.torque_stiffness_nm_per_rad = state.torque_stiffness_used_nm_per_rad
            message.force_damping_n_s_per_m = state.force_damping_n_s_per_m
            message.torque_damping_nm_s_per_rad = state.torque_damping_nm_s_per_rad
            message.clamp_active = state.force_clamp_active or state.torque_clamp_active
            message.displacement_ratio, message.rotation_ratio = state.force_ratio, state.torque_ratio
            message.band, message.rotation_band = BAND_CODES[state.force_band], BAND_CODES[state.torque_band]
            message.commanded_displacement_m = float(np.linalg.norm(self.hand[0] - self.hand_at_grasp_m))
            message.force_n = float(np.linalg.norm(force_world_n))
            message.torque_nm = float(np.linalg.norm(torque_world_nm))
            message.hard_to_assemble = info.max_force_n is not None and spring_force_n > info.max_force_n
        self.state_publisher.publish(message)

    def _core_event(self, event, stamp, sample: PartSample) -> None:
        if isinstance(event, HardToAssemble):
            text = (f"{event.part_name!r} is hard to assemble: spring force {event.force_norm_n:.3g} N exceeds "
                    f"the maximum assembly force {event.max_force_n:.3g} N")
            self.get_logger().warning(text)
            self._event(AssemblyEvent.KIND_HARD_TO_ASSEMBLE, stamp, text, event.part_name, event.force_norm_n, sample)
        elif isinstance(event, WrongDirection):
            text = (f"{event.part_name!r} is blocked along the commanded {event.spring} direction "
                    f"{np.round(event.commanded_direction_world, 3).tolist()} (free fraction {event.free_fraction:.2f}): "
                    "change how the force is applied")
            self.get_logger().warning(text)
            self._event(AssemblyEvent.KIND_WRONG_DIRECTION, stamp, text, event.part_name, event.ratio, sample)
        elif isinstance(event, ExperienceUpdated):
            text = (f"experience updated: {event.part_name!r} {event.spring} stiffness "
                    f"{event.stiffness:.4g} ({'constrained' if event.constrained else 'free'} space)")
            self.get_logger().info(text)
            self._event(AssemblyEvent.KIND_EXPERIENCE_UPDATED, stamp, text, event.part_name, event.stiffness, sample)

    def _event(self, kind: int, stamp, text: str, part: str | None = None, value: float = math.nan,
               pose: PartSample | None = None) -> None:
        event = AssemblyEvent()
        event.header.stamp, event.header.frame_id = stamp, self.frame_id
        event.kind, event.source, event.message, event.value = kind, self.get_name(), text, float(value)
        event.parts = [part] if part else []
        if pose is not None:
            event.pose = arrays_to_pose(pose.position_m, pose.quat_xyzw)
        self.event_publisher.publish(event)

    def _reject(self, text: str, stamp, throttle_s: float | None = None) -> None:
        """Log a rejected input and raise a REJECTED_INPUT event; ``throttle_s`` for streams that may repeat at rate."""
        self.rejected_count += 1
        if throttle_s is None:
            self.get_logger().warning(text)
        elif log_due(self, "reject", throttle_s):
            self.get_logger().warning(text)
        self._event(AssemblyEvent.KIND_REJECTED_INPUT, self._stamp_or_now(stamp), text)

    def _reject_once(self, key: str, text: str, stamp) -> None:
        """Reject a recurring fault (one per part-state stream at 1 kHz) with one event and a throttled log."""
        self.rejected_count += 1
        if key not in self._reported:
            self._reported.add(key)
            self._event(AssemblyEvent.KIND_REJECTED_INPUT, self._stamp_or_now(stamp), text)
        if log_due(self, f"reject_once:{key}", 1.0):
            self.get_logger().warning(text)

    # -- shutdown ------------------------------------------------------------------------

    def destroy_node(self) -> None:
        if not self._destroyed:
            self._destroyed = True
            if self.held is not None:
                self.controller.release()
                self.held = None
            self._save_table()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(StiffnessControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
