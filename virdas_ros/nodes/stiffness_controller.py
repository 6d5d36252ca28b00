"""Stiffness controller node: hand pose and grasp to a wrench on the held part
(variable-stiffness spring; docs/stiffness-node.md)."""

from __future__ import annotations

import sys

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node

from virdas_msgs.msg import AssemblyEvent, GraspState, JointSpecArray
from virdas_ros.core.errors import InputError, StiffnessError, VirdasError
from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.grasp_selection import nearest_part, sampled_part_motion
from virdas_ros.core.joint_motion import JointGeometry
from virdas_ros.core.hand_loop import GraspIntent, HandStampGate, LoopDelayEstimate
from virdas_ros.core.stiffness import (
    ExperienceUpdated, HardToAssemble, SpringCommand, StiffnessController, WrongDirection,
)
from virdas_ros.physics.scene_loader import load_scene
from virdas_ros.ros.conversions import time_to_seconds
from virdas_ros.ros.lockstep import LockstepAcknowledger
from virdas_ros.ros.log_gate import log_due
from virdas_ros.ros.part_state_intake import PartStateIntake
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.stiffness_messages import StiffnessOutputs, hand_pose_arrays, joint_geometries
from virdas_ros.ros.stiffness_parameters import declare_scene_path, declare_stiffness_parameters
from virdas_ros.ros.subscriptions import MAX_TAKEN, message_waiting, take_waiting
from virdas_ros.ros.topics import GLOVE_GRASP, HAND_POSE, JOINT_SPECS, LATCHED_QOS, STREAM_QOS

EVENT_KINDS = {HardToAssemble: AssemblyEvent.KIND_HARD_TO_ASSEMBLE, WrongDirection: AssemblyEvent.KIND_WRONG_DIRECTION,
               ExperienceUpdated: AssemblyEvent.KIND_EXPERIENCE_UPDATED}


class StiffnessControllerNode(Node):
    """Subscribes hand pose, grasp, part states, joint specs; publishes the hand wrench, stiffness state, events."""

    def __init__(self, *, context=None, node_name: str = "stiffness_controller", **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        scene = load_scene(declare_scene_path(self))
        params = self.params = declare_stiffness_parameters(self, scene.spec.timestep_s)
        self.table_path, self.tracker_timeout_s, self.frame_id = params.table_path, params.tracker_timeout_s, params.frame_id
        self.mode, self.spring_in_physics = params.mode, params.spring_in_physics
        self.parts = {part.name: part for part in scene.parts}  # mass_kg, inertia_kg_m2 (3, 3), spec (fixed, max force)
        self.fixed_parts = {name for name, part in self.parts.items() if part.spec.fixed}
        # Each part's weight, which the hand carries besides the spring's assembly force [N].
        gravity_m_s2 = np.asarray(scene.spec.gravity_m_s2, dtype=float) if params.gravity_compensation else np.zeros(3)
        self.carried_n = {name: -part.mass_kg * gravity_m_s2 for name, part in self.parts.items()}
        self.table, self.table_warnings = ExperienceTable.load(self.table_path)
        for warning in self.table_warnings:
            self.get_logger().warning(warning)
        self.delay = LoopDelayEstimate(params.loop_delay_s, params.part_state_timeout_s, params.slow_loop_warning_s)
        self.controller = StiffnessController(self.table, params.stiffness_config())
        self.stamps = HandStampGate(self.tracker_timeout_s, params.max_stamp_jump_s)
        self.intent = GraspIntent()
        self.hand_poses_received = self.hand_poses_superseded = 0  # superseded: a newer pose was waiting, no update
        self.joints: list[JointGeometry] = []
        self.hand: tuple[np.ndarray, np.ndarray] | None = None
        self._destroyed = False
        self.out = out = StiffnessOutputs(self, self.frame_id, self.spring_in_physics, self.mode == "geometric")
        self.spring_publisher, self.state_publisher = out.spring_publisher, out.state_publisher
        self.event_publisher = out.event_publisher
        self._hand_subscription = self.create_subscription(PoseStamped, HAND_POSE, self._on_hand_pose, STREAM_QOS)
        self._grasp_subscription = self.create_subscription(GraspState, GLOVE_GRASP, self._on_grasp, STREAM_QOS)
        sim_time = self.get_parameter("use_sim_time").value
        self.states = PartStateIntake(self, self.delay, self.parts, out, polled=not sim_time)
        # Taken before each hand pose and glove sample on simulated time (docs/simulated-time.md).
        self._state_subscriptions = (self.states.subscription, self.create_subscription(
            JointSpecArray, JOINT_SPECS, self._on_joint_specs, LATCHED_QOS))
        self._lockstep = (LockstepAcknowledger(self, [self._hand_subscription.topic_name, self._grasp_subscription.topic_name])
                          if sim_time else None)
        self.create_timer(self.tracker_timeout_s / 4.0, self._on_timer)
        self.get_logger().info(f"scene {scene.spec.name!r} ({len(self.parts)} parts), step {params.timestep_s:g} s, "
                               f"table {self.table_path}")

    # The grasp state is the core's; these name it for logs and tests.
    held = property(lambda self: self.controller.grasped_part)
    part_states = property(lambda self: self.states.samples())  # each part's newest valid state, read now
    glove_grasping = property(lambda self: self.intent.glove_closed)
    grasp_pending = property(lambda self: self.intent.pending)
    physics_silent = property(lambda self: self.delay.silent)
    loop_too_slow = property(lambda self: self.delay.too_slow)
    part_state_timeout_s = property(lambda self: self.delay.part_state_timeout_s)
    rejected_count = property(lambda self: self.out.rejected_count)
    # Settable, so that a benchmark can wrap it to record what is published.
    wrench_publisher = property(lambda self: self.out.wrench_publisher,
                                lambda self, publisher: setattr(self.out, "wrench_publisher", publisher))

    def _now_ns(self) -> int:
        """The node's clock [ns]: simulated time on a lockstep replay, so that a replay does not depend on the machine."""
        return self.get_clock().now().nanoseconds

    # -- inputs --------------------------------------------------------------------------

    def _take_states_sent_before(self) -> None:
        """On simulated time, first take the part states and joint specs waiting: they were sent before the input."""
        for subscription in self._state_subscriptions if self._lockstep is not None else ():
            for waiting in take_waiting(subscription):
                subscription.callback(waiting)

    def _ack(self, subscription, stamp) -> None:  # on simulated time: the player waits for it
        if self._lockstep is not None:
            self._lockstep.ack(subscription.topic_name, stamp)

    def _on_hand_pose(self, message: PoseStamped) -> None:
        """Take every hand pose already waiting too and act on the newest: behind a fast tracker (1 kHz) one update
        and wrench per pose would fall behind, and a wrench computed from a pose a second old drives the part
        unstably. The older ones are checked and recorded, no more."""
        self._take_states_sent_before()
        for waiting in take_waiting(self._hand_subscription, MAX_TAKEN if self.params.newest_pose_only else 0):
            self._hand_pose(message, newest=False)
            message = waiting
        try:
            self._hand_pose(message, newest=True)
        finally:
            self._ack(self._hand_subscription, message.header.stamp)

    def _hand_pose(self, message: PoseStamped, newest: bool) -> None:
        self.hand_poses_received += 1
        stamp = message.header.stamp
        try:
            hand = hand_pose_arrays(message, self.frame_id)
            now_ns = self._now_ns()
            new_time_base = self.stamps.check(time_to_seconds(stamp), now_ns, self.held is not None)
        except InputError as error:
            self.out.reject(f"rejected hand pose: {error}; no force from it", stamp, throttle_s=0.5)
            if newest:
                self.out.zero_wrench(stamp, self.held)
            return
        if new_time_base and self.held is not None:
            # The spring's time runs on the old base: end this grasp, and take the part again on the new one.
            self._release("the tracker's stamps start a new time base", stamp, publish_wrench=False)  # this pose's wrench follows
            self.intent.rearm()
        self.hand = hand
        self.stamps.accept(time_to_seconds(stamp), now_ns)
        if not newest:
            self.hand_poses_superseded += 1
        elif self.intent.pending:
            self._try_grasp(stamp)
            self.out.zero_wrench(stamp, self.held)  # the spring is unstretched at the grasp
        elif self.held is not None:
            self._update(stamp, hand, now_ns * 1e-9)
        else:
            self.out.zero_wrench(stamp, self.held)

    def _on_grasp(self, message: GraspState) -> None:
        self._take_states_sent_before()
        try:
            change = self.intent.glove(bool(message.grasping))
            if change == "grasp" and self._tracker_alive():
                self._try_grasp(message.header.stamp)
            elif change == "release" and self.held is not None:
                self._release("the glove opened", self.out.stamp_or_now(message.header.stamp))
        finally:
            self._ack(self._grasp_subscription, message.header.stamp)

    def _on_joint_specs(self, message: JointSpecArray) -> None:
        self.joints, rejected = joint_geometries(message, self.parts)
        for text in rejected:
            self.out.reject(text, message.header.stamp)
        self.get_logger().info(f"{len(self.joints)} joint(s): {', '.join(f'{j.name} ({j.type})' for j in self.joints) or 'none'}")

    def _on_timer(self) -> None:
        self.part_states  # noqa: B018 -- a bad or unknown part's state is reported without waiting for a hand pose
        if self.held is not None and not self._tracker_alive():
            self._release(f"the tracker has been silent for {self.stamps.silent_for_s(self._now_ns()):.3f} s "
                          f"(> {self.tracker_timeout_s:g} s)", self.get_clock().now().to_msg())
            # The glove still holds: grasp again at the next valid hand pose (a dropout, e.g. a cut network link,
            # must not end the grasp for good while the hand stays closed).
            self.intent.rearm()

    def _tracker_alive(self) -> bool:
        # A pose waiting to be taken is not a silent tracker: a busy executor can run this timer before the poses behind it.
        return self.stamps.received_ns is not None and (
            self.stamps.heard_within_timeout(self._now_ns()) or message_waiting(self._hand_subscription, self.context))

    # -- grasp, update, release ----------------------------------------------------------

    def _try_grasp(self, stamp) -> None:
        if not self.part_states or self.hand is None:
            # Nothing known yet (a controller restarted while the glove is closed hears the glove before the
            # physics): the grasp waits for the part states instead of being refused.
            if log_due(self, "grasp_waits", 1.0):
                self.get_logger().info("grasp waits for the first part states")
            return
        self.intent.pending = False
        choice = nearest_part(self.hand[0], self.part_states, self.fixed_parts, self.params.grasp_radius_m)
        if choice.part_name is None:
            self.out.reject(choice.refusal(self.hand[0], self.params.grasp_radius_m), stamp)
            return
        name = choice.part_name
        part, sample = self.parts[name], self.part_states[name]
        motion = self._motion(name)
        try:
            state = self.controller.grasp(name, part.mass_kg, part.inertia_kg_m2, (sample.com_m, sample.quat_xyzw),
                                          self.hand, motion.constrained, self.stamps.stamp_s, part.spec.max_assembly_force_n)
        except VirdasError as error:
            self.out.reject(f"grasp of {name!r} refused: {error}", stamp)
            return
        self.out.event(AssemblyEvent.KIND_GRASPED, stamp, f"grasped {name!r} ({choice.distance_m:.3f} m from the hand, "
                       f"{'constrained' if motion.constrained else 'free'} space)", name, pose=sample)
        self.get_logger().info(f"grasped {name!r}: Cf {state.force.stiffness_used:.4g} N/m "
                               f"({state.force.source}), Cs {state.torque.stiffness_used:.4g} N m/rad")
        self.out.state(stamp, state)
        # The spring unstretched at the grasp: the part is held (and carried) from this pose on.
        unstretched = SpringCommand(sample.com_m, sample.quat_xyzw, state.force.stiffness_used, state.force.damping,
                                    state.torque.stiffness_used, state.torque.damping, np.zeros(3), np.zeros(3))
        self.out.spring(stamp, name, unstretched, self.carried_n[name], sample)

    def _motion(self, name: str, samples=None):
        motion = sampled_part_motion(name, self.part_states if samples is None else samples, self.joints, self.fixed_parts)
        if motion.warnings and log_due(self, "free_motion", 1.0):  # _motion runs on every update of a held part
            for warning in motion.warnings:
                self.get_logger().warning(f"free motion of {name!r} unknown: {warning}")
        return motion

    def _update(self, stamp, hand: tuple[np.ndarray, np.ndarray], now_s: float) -> None:
        name = self.held
        # The spring needs no new part state unless the part changes space: sent before reading them, it reaches the
        # physics sooner; the update below sends it again only if it came out different.
        early = self.controller.spring_for(self.stamps.stamp_s, hand)
        if early is not None:
            self.out.spring(stamp, name, early, self.carried_n[name], self.states.last_read()[name])
        samples = self.part_states
        sample = samples[name]
        motion = self._motion(name, samples)
        if self.delay.check_silent(now_s):
            self.get_logger().warning(f"no part state for {self.delay.age_s(now_s):.3f} s (> {self.delay.part_state_timeout_s:g}"
                                      f" s): holding the stiffness of {name!r} and the loop-delay estimate until they return")
        # The clamp must hold for the delay this graph really has (separate processes, a busy machine).
        delay_s = self.delay.estimate_s(now_s) if self.params.measure_loop_delay else None
        try:
            command = self.controller.update(  # its spring goes out at once, unless it is the early one again
                self.stamps.stamp_s, hand, (sample.com_m, sample.quat_xyzw), sample.twist, motion.constrained,
                motion.free_motion, name, delay_s, self.delay.silent,
                on_spring=lambda spring: None if early is not None and spring.same_as(early) else self.out.spring(
                    stamp, name, spring, self.carried_n[name], sample))
        except InputError as error:
            self.out.reject(f"rejected update of {name!r}: {error}; no force from it", stamp, throttle_s=0.5)
            self.out.zero_wrench(stamp, self.held)
            return
        except StiffnessError as error:
            self.get_logger().error(f"stiffness controller failed for {name!r}: {error}")
            self._release(f"the controller failed ({error})", stamp, publish_wrench=False)
            self.out.zero_wrench(stamp, self.held)
            return
        self.out.wrench(stamp, name, command.force_world_n + self.carried_n[name], command.torque_world_nm)
        self.out.state(stamp, command.state, command.force_world_n, command.torque_world_nm)
        for event in command.events:  # one logger call per severity: rclpy's logger keys its call sites by line
            if isinstance(event, ExperienceUpdated):
                self.get_logger().info(event.text())
            else:
                self.get_logger().warning(event.text())
            self.out.event(EVENT_KINDS[type(event)], stamp, event.text(), event.part_name, event.value, sample)
        if self.params.measure_loop_delay and not self.spring_in_physics:  # only a held wrench is clamped for the delay
            report = self.delay.slow_loop_report(name, self.controller.config.loop_delay_s, command.state, now_s)
            if report is not None and report.slow:
                self.get_logger().warning(report.text)
            elif report is not None:
                self.get_logger().info(report.text)

    def _release(self, reason: str, stamp, publish_wrench: bool = True) -> None:
        name = self.held
        self.delay.too_slow = False
        self.controller.release()
        if publish_wrench:
            self.out.zero_wrench(stamp, self.held)
        self._save_table()
        self.out.event(AssemblyEvent.KIND_UNGRASPED, stamp, f"released {name!r}: {reason}", name, pose=self.part_states.get(name))
        self.get_logger().info(f"released {name!r}: {reason}")
        self.out.state(stamp, None)

    def _save_table(self) -> None:
        try:
            self.table.save(self.table_path)
        except (OSError, ValueError) as error:
            self.get_logger().error(f"experience table not saved to {self.table_path}: {error}")

    def destroy_node(self) -> None:
        if not self._destroyed:
            self._destroyed = True
            if self.held is not None:
                self.controller.release()
            self._save_table()
            self.states.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(StiffnessControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
