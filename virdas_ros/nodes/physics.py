"""Physics node: steps the scene's engine, applies hand wrenches and joint specs, publishes states, contacts, markers, /clock.

The node reads its parameters (ros/physics_parameters.py), converts messages (ros/physics_messages.py)
and publishes; the hand's input is physics/hand_input.py, the time policy core/scene_clock.py, the
re-simulation queue core/replay_queue.py, interference events physics/interference_report.py.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import MarkerArray

from virdas_msgs.msg import (
    AssemblyEvent, ContactConstraintArray, HandSpring, HandWrench, JointSpecArray, PartStateArray, StiffnessState,
)
from virdas_ros.core.errors import InputError, VirdasError
from virdas_ros.core.geometry import as_unit_quaternion, as_vector3
from virdas_ros.core.joint_ranges import declared_joints
from virdas_ros.core.pace import PaceMonitor, PaceReport
from virdas_ros.core.replay_queue import ReplayQueue
from virdas_ros.core.scene_clock import ResumeHold, SceneClock, TickPhase, tick_chunks
from virdas_ros.physics.checkpoint import Checkpointer
from virdas_ros.physics.factory import make_engine
from virdas_ros.physics.hand_input import HandInput
from virdas_ros.physics.interface import PartOutputs, PhysicsEngine
from virdas_ros.physics.interference_report import InterferenceReport
from virdas_ros.physics.scene_loader import load_scene
from virdas_ros.ros.cdr import DecodedHandSpring, decode_hand_spring, decode_pose_stamped
from virdas_ros.ros.conversions import seconds_to_time, time_to_ns, time_to_seconds
from virdas_ros.ros.lockstep import LockstepAcknowledger
from virdas_ros.ros.log_gate import log_due
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.physics_messages import (
    contact_message, event_message, joints_from_specs, load_replay_inputs, markers_message, spring_from_msg, states_cdr,
    wrench_from_msg,
)
from virdas_ros.ros.physics_parameters import declare_physics_parameters
from virdas_ros.ros.names import SCENE_FRAME
from virdas_ros.ros.subscriptions import subscription_taking_waiting, take_each_waiting
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS, CLOCK, EVENT_QOS, HAND_POSE, HAND_SPRING, HAND_WRENCH, JOINT_SPECS, LATCHED_QOS, MARKERS, PART_CONTACTS,
    PART_STATES, STIFFNESS_STATE, STREAM_QOS,
)


class PhysicsNode(Node):
    """Runs a physics engine (``make_engine``: BulletEngine or ReferenceEngine) on ``scene`` at ``rate_hz``;
    see docs/scene-format.md and the module docstring. Parameters: ``ros/physics_parameters.PhysicsParameters``.

    With ``checkpoint_file`` set, the node writes its state there every ``checkpoint_period_s`` of wall
    time and, when it starts and finds a checkpoint of the same scene file younger than
    ``checkpoint_max_age_s``, resumes from it instead of the scene's initial poses (docs/reliability.md),
    holding its simulation until the first hand input arrives or ``resume_wait_s`` ends (``ResumeHold``).
    """

    def __init__(self, *, context=None, node_name: str = "physics",
                 engine_factory: Callable[..., PhysicsEngine] = make_engine, **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        p = declare_physics_parameters(self)
        self.lockstep, self.publish_clock, self.max_steps_per_tick = p.use_clock_lockstep, p.publish_clock, p.max_steps_per_tick
        self.steps_per_publish, self.markers_period_s, self.publishes_per_contacts = (
            p.steps_per_publish, p.markers_period_s, p.publishes_per_contacts)
        # the scene time of engine time 0: the first /clock in lockstep, the first recorded input in a re-simulation
        self.clock = SceneClock(origin_fixed=bool(p.replay_inputs), max_jump_s=p.max_clock_jump_s)
        self.scene = load_scene(p.scene)
        # The scene's joints bound every joint spec of the same pair: a spec may narrow their ranges, never widen them.
        self.declared_joints = declared_joints(self.scene.spec.joints, {s.name: s.part2world for s in self.scene.spec.parts})
        # resolved once: a path resolution per part per marker message is a filesystem walk
        self.mesh_uris = {part.name: Path(part.spec.mesh_path).resolve().as_uri() for part in self.scene.parts}
        self.engine = engine_factory(self.scene, **p.engine_options())
        self.hand = HandInput(self.engine, **p.hand_input_options())
        self.interference = InterferenceReport(p.interference_episode_gap_s)
        self.state_publisher = self.create_publisher(PartStateArray, PART_STATES, STREAM_QOS)
        self.contact_publisher = self.create_publisher(ContactConstraintArray, PART_CONTACTS, STREAM_QOS)
        self.marker_publisher = self.create_publisher(MarkerArray, MARKERS, 10)
        self.event_publisher = self.create_publisher(AssemblyEvent, ASSEMBLY_EVENTS, EVENT_QOS)
        self.clock_publisher = self.create_publisher(Clock, CLOCK, 10) if self.publish_clock else None
        # Re-simulation: the wrenches and joint specs come from a recorded session, each applied at
        # its recorded time on the recorded clock, so every run steps through the same inputs.
        self.replay: ReplayQueue[object] = ReplayQueue(())
        if p.replay_inputs:
            self.replay = ReplayQueue(load_replay_inputs(p.replay_inputs))
            # Engine time 0 is the first recorded input, whatever clock message arrives first.
            self.clock.origin_s = self.replay.first_time_s
            self.get_logger().info(f"re-simulating {len(self.replay)} recorded inputs from {p.replay_inputs}")
        # (subscription, handler), taken before each lockstep step. Each callback takes what waits behind its message
        # too: the newest input holds (one per wake-up would lag the hand). Handlers looked up at each call: tests wrap them.
        # Raw (bytes): the spring is read without rclpy's message objects, the wrench and the stiffness state
        # deserialized only when used.
        inputs: list[tuple[type, str, str, QoSProfile, bool]] = [] if p.replay_inputs else [
            (JointSpecArray, JOINT_SPECS, "on_joint_specs", LATCHED_QOS, False),
            (HandSpring, HAND_SPRING, "on_spring_data", STREAM_QOS, True),
            (HandWrench, HAND_WRENCH, "on_wrench_data", STREAM_QOS, True)]
        inputs.append((StiffnessState, STIFFNESS_STATE, "on_stiffness_state_data", STREAM_QOS, True))
        if self.hand.follow_hand_pose:  # the held spring moves on with each hand pose (physics/hand_input.py)
            inputs.append((PoseStamped, HAND_POSE, "on_hand_pose_data", STREAM_QOS, True))
        self._input_subscriptions = []
        self._input_names: dict[object, str] = {}  # subscription -> its handler's name
        self._copies_unheard = False  # the wrench and stiffness-state copies unsubscribed (stop_hearing_copies)
        self.hand_moved = False  # a spring or a hand pose moved the held spring on since the last state published
        self.spring_frame_id = SCENE_FRAME  # the frame of the newest spring, which hand poses must be in
        step_on_spring = p.step_on_spring and not self.lockstep
        for message_type, topic, name, qos, raw in inputs:
            def handle(message, name=name) -> None:
                getattr(self, name)(message)
            after = self.step_for_new_spring if step_on_spring and name in ("on_spring_data", "on_hand_pose_data") else None
            subscription = subscription_taking_waiting(self, message_type, topic, handle, qos, after, raw)
            self._input_subscriptions.append((subscription, handle))
            self._input_names[subscription] = name
        # Taken before each step of a tick too: a pose that arrives during a tick's steps moves the rest of them,
        # and the tick's state answers it (an empty take costs about 2 us).
        self._hand_pose_input = [self._input_subscriptions[-1]] if self.hand.follow_hand_pose else []
        self.last_markers_s, self.publishes = -math.inf, 0
        self.steps_behind = self.steps_done = 0
        self.pace = PaceMonitor()
        self.checkpoints = Checkpointer(p.checkpoint_file, p.scene, p.checkpoint_period_s) if p.checkpoint_file else None
        resumed_outage_s = self.resume_from_checkpoint(self.checkpoints, p.checkpoint_max_age_s) if self.checkpoints else None
        # After a resume the simulation stands still until the first hand wrench (or the wait ends).
        self.hold = ResumeHold()
        if resumed_outage_s is not None:
            self.hold.start(time.monotonic(), p.resume_wait_s)
        self.last_states_stamp = Time()  # of the newest part states published
        self.last_clock_s: float | None = None
        self.tick_timer: Timer | None = None  # wall clock only
        self.tick_phase = TickPhase(1.0 / p.publish_rate_hz if p.publish_rate_hz > 0 else 0.0,
                                    p.tick_lead_s if step_on_spring else 0.0)
        if self.lockstep:
            clock_subscription = self.create_subscription(Clock, CLOCK, self.on_clock, 10)
            self._clock_topic = clock_subscription.topic_name
            self.lockstep_acks = LockstepAcknowledger(self, [self._clock_topic])
        else:
            if resumed_outage_s is not None:
                # Stamps go on from the wall time now: the outage is a gap, not a rewind.
                self.clock.origin_s += resumed_outage_s
            self.clock.start_wall(time.monotonic(), self.engine.time)
            self.tick_timer = self.create_timer(1.0 / p.publish_rate_hz, self.on_tick)
        self.get_logger().info(f"scene {self.scene.spec.name!r}: {len(self.engine.part_names)} parts, "
                               f"{len(self.engine.joints)} joints, {p.rate_hz:g} Hz, {p.mode}, {p.engine} engine, "
                               f"{p.joint_design} joints")

    wrenches = property(lambda self: self.hand.wrenches, doc="The held hand wrenches (``HandInput.wrenches``).")
    springs = property(lambda self: self.hand.springs, doc="The held hand springs (``HandInput.springs``).")
    time_origin_s = property(lambda self: self.clock.origin_s, doc="The scene time [s] of engine time 0.")

    # --- checkpoint --------------------------------------------------------------------------
    def resume_from_checkpoint(self, checkpoints: Checkpointer, max_age_s: float) -> float | None:
        """Restore the checkpoint if there is a usable one; its age [s], or None (starting from the scene)."""
        resumed = checkpoints.resume(self.engine, max_age_s, time.time())
        if resumed.found:
            self.get_logger().warning(resumed.note)
        else:
            self.get_logger().info(resumed.note)
        if resumed.checkpoint is None:
            return None
        self.clock.origin_s = resumed.checkpoint.time_origin_s
        self.steps_done = int(round(resumed.checkpoint.state.time_s / self.engine.timestep))
        return resumed.age_s

    def holding_for_resume(self) -> bool:
        """True while a resumed node waits for its first hand wrench (the stiffness controller sends one
        per hand pose, held or not); ends the hold after ``resume_wait_s`` without one."""
        if self.hold.waiting(time.monotonic()):
            return True
        self.end_resume_hold("no hand wrench within resume_wait_s")
        return False

    def end_resume_hold(self, why: str) -> None:
        if not self.hold.end():
            return
        if not self.lockstep:  # wall time spent holding is a gap in the stamps, not simulated time
            self.clock.skip_wall_gap(time.monotonic(), self.engine.time)
        self.get_logger().info(f"simulation goes on from the checkpoint: {why}")

    def maybe_checkpoint(self) -> None:
        if self.checkpoints is None:
            return
        try:
            self.checkpoints.write_due(self.engine, self.clock.origin_s, time.monotonic(), time.time())
        except (OSError, ValueError) as error:  # ValueError: a non-finite state, which JSON cannot hold
            if log_due(self, "checkpoint", 10.0):
                self.get_logger().error(f"cannot write checkpoint {self.checkpoints.path}: {error}")

    # --- inputs ------------------------------------------------------------------------------
    def on_spring_data(self, data: bytes) -> None:
        """A serialized hand spring, the live input: read from its bytes, without rclpy's message objects."""
        try:
            spring = decode_hand_spring(data)
        except InputError as error:
            self.reject(str(error), [])
        else:
            self.handle_spring(spring)

    def on_hand_pose_data(self, data: bytes) -> None:
        """A serialized hand pose: it moves the held spring on (``follow_hand_pose``). A pose that is not one, in
        another frame or not finite is left alone here: the controller rejects it with an event."""
        try:
            pose = decode_pose_stamped(data)
            if pose.frame_id and self.spring_frame_id and pose.frame_id != self.spring_frame_id:
                return
            position_m = as_vector3(pose.values[:3], "hand pose position")
            quat_xyzw = as_unit_quaternion(pose.values[3:], "hand pose orientation")
        except InputError:
            return
        if self.hand.take_hand_pose(pose.stamp_ns, position_m, quat_xyzw):
            self.hand_moved = True

    def on_wrench_data(self, data: bytes) -> None:
        """A serialized hand wrench: the input until a spring has come, then the viewers' copy, not even deserialized."""
        if self.hand.spring_seen:
            self.end_resume_hold("the hand wrench is back")
        else:
            self.handle_wrench(deserialize_message(data, HandWrench))

    def on_stiffness_state_data(self, data: bytes) -> None:
        """Geometric mode turns a wrench back into the displacement the controller's spring asked for, so it divides
        by that spring's own stiffness when it knows it (so do the drag lines of wrenches); else nothing to read."""
        if self.engine.mode == "geometric" or not self.hand.spring_seen:
            self.on_stiffness_state(deserialize_message(data, StiffnessState))

    def handle_wrench(self, message: HandWrench) -> None:
        self.end_resume_hold("the hand wrench is back")
        if self.hand.spring_seen:  # the spring is the input; this wrench is the copy for viewers
            return
        part = message.part
        if not part:  # the stiffness controller holds nothing: no hand force on any part
            self.hand.release_wrenches()
            return
        try:
            force_n, torque_nm = wrench_from_msg(message, self.engine.part_names)
        except VirdasError as error:
            self.reject(str(error), [part])
        else:
            self.hand.take_wrench(part, force_n, torque_nm)

    def handle_spring(self, message: HandSpring | DecodedHandSpring) -> None:
        """The stiffness controller's spring for the held part ("" = nothing held), evaluated from the next step on."""
        self.end_resume_hold("the hand spring is back")
        self.hand.spring_seen = True
        part = message.part
        if not part:
            self.hand.release_all()
            return
        try:
            spring = spring_from_msg(message, self.engine.part_names)
        except VirdasError as error:
            self.reject(str(error), [part])
            return
        if isinstance(message, DecodedHandSpring):
            stamp_ns, self.spring_frame_id = message.stamp_ns, message.frame_id
        else:
            stamp = message.header.stamp
            stamp_ns, self.spring_frame_id = time_to_ns(stamp), message.header.frame_id
        if self.hand.take_spring(spring, stamp_ns):  # one part is held at a time
            self.hand_moved = True

    def on_stiffness_state(self, message: StiffnessState) -> None:
        if message.grasped:
            self.hand.use_spring_stiffness(message.force_stiffness_n_per_m, message.torque_stiffness_nm_per_rad)

    def on_joint_specs(self, message: JointSpecArray) -> None:
        joints, rejections = joints_from_specs(message.joints, self.engine, self.declared_joints)
        for text, parts in rejections:
            self.reject(text, parts)
        try:
            changes = self.engine.set_joints(joints)
        except VirdasError as error:
            self.reject(str(error), [])
            return
        if changes.added or changes.changed or changes.removed:
            self.get_logger().info(f"joints added {list(changes.added)}, changed {list(changes.changed)}, "
                                   f"removed {list(changes.removed)}")

    def on_clock(self, message: Clock) -> None:
        """Step to the clock and acknowledge it (the bag player's lockstep barrier).

        Whatever was sent before this clock (wrenches, joint specs, stiffness states) is taken first:
        an executor may serve the clock before them, and they belong to the time before it. A clock
        that brings no step (the first, or one sent again) publishes the current states, so that a
        node that joined late gets them.
        """
        take_each_waiting(self._input_subscriptions)
        target_s = time_to_seconds(message.clock)
        published = self.steps_done
        self.step_to_clock(target_s)
        if self.steps_done == published and (self.last_clock_s is None or target_s <= self.last_clock_s):
            self.publish_outputs()
        self.last_clock_s = target_s
        self.lockstep_acks.ack(self._clock_topic, message.clock, self.last_states_stamp)

    def step_to_clock(self, target_s: float) -> None:
        if self.holding_for_resume():  # re-based at every tick while holding: the held clock time is not caught up
            self.clock.hold_at(target_s, self.engine.time)
            return
        due, skipped_s = self.clock.steps_to_clock(target_s, self.engine.time, self.engine.timestep, self.steps_done)
        if skipped_s is not None:
            self.reject(f"/clock jumped {skipped_s:.3f} s ahead of the simulation (more than "
                        f"max_clock_jump_s {self.clock.max_jump_s:g} s): the gap is skipped, not simulated", [])
            return
        for _ in range(due // self.steps_per_publish):  # whole publish periods on the grid
            self.advance(self.steps_per_publish)
            self.publish_outputs()
        self.maybe_checkpoint()

    def on_tick(self) -> None:
        self.stop_hearing_copies()
        # A tick brought forward after an answer (TickPhase) goes back to the period and publishes no state of its own:
        # the next answer is due shortly and brings it.
        early = self.tick_phase.ticked()
        if early:
            self.rearm_tick(self.tick_phase.period_s)
        if self.holding_for_resume():
            return
        wall_s = time.monotonic()
        self.clock.first_wall_tick(wall_s, self.engine.time)
        due = self.clock.wall_steps_due(wall_s, self.engine.timestep, self.steps_done, self.steps_behind)
        steps = min(due, self.max_steps_per_tick)
        if due > steps:  # cannot keep up: let the simulation run slower than real time
            self.steps_behind += due - steps
        # Told once per slow spell, with the factor reached, not per tick: an rclpy logger call costs
        # a caller lookup every time, throttled or not, and a late tick has no time to spare.
        pace = self.pace.update(wall_s, self.engine.time, due > steps)
        if pace is not None:
            self.report_pace(pace)
        if steps > 0:
            chunks = tick_chunks(steps, self.steps_per_publish)
            for index, chunk in enumerate(chunks):  # a state every publish period
                if index:  # a tick of many steps (catching up) takes new input between them, as the executor would
                    take_each_waiting(self._input_subscriptions)
                self.advance(chunk)
                # (a hand pose taken during the steps is owed its state)
                self.publish_outputs(with_states=not early or index < len(chunks) - 1 or self.hand_moved)
            self.maybe_checkpoint()

    def rearm_tick(self, period_s: float) -> None:
        """The next tick ``period_s`` from now, and every ``period_s`` after it until re-armed (a cancelled timer stays
        cancelled: a reset would start it again)."""
        timer = self.tick_timer
        if timer is not None and not timer.is_canceled():
            timer.timer_period_ns = round(period_s * 1e9)
            timer.reset()

    def stop_hearing_copies(self) -> None:
        """Once a spring has come, the hand wrench is the viewers' copy, and so is the stiffness state unless geometric
        mode divides by it: unsubscribe them, so that they wake the physics no more (two wake-ups a hand pose). Called
        from the tick, outside any loop over the inputs."""
        if not self.hand.spring_seen or self._copies_unheard:
            return
        self._copies_unheard = True
        unheard = {"on_wrench_data"} | ({"on_stiffness_state_data"} if self.engine.mode != "geometric" else set())
        kept = []
        for subscription, handle in self._input_subscriptions:
            if self._input_names[subscription] in unheard:
                self.destroy_subscription(subscription)
            else:
                kept.append((subscription, handle))
        self._input_subscriptions = kept

    def step_for_new_spring(self) -> None:
        """As a spring or a hand pose moves the held spring on to a hand pose not yet acted on, take the steps due
        (and the next, if due within a step) and publish the part states: the state that answers the hand leaves at
        once, not at the next tick (up to a publish period later). Contacts and markers keep the ticks' rates."""
        moved, self.hand_moved = self.hand_moved, False
        if not moved or not self.hand.springs or self.hold.active:
            return
        started_s = time.monotonic()
        steps = min(self.clock.steps_due_within(started_s, self.engine.timestep, self.steps_done, self.steps_behind),
                    self.max_steps_per_tick)
        if steps > 0:
            self.advance(steps)
            self.publish_states()
            self.maybe_checkpoint()
            delay_s = self.tick_phase.answered(started_s, time.monotonic())
            if delay_s is not None:
                self.rearm_tick(delay_s)

    def report_pace(self, pace: PaceReport) -> None:
        if pace.behind:
            self.event(AssemblyEvent.KIND_BEHIND_REAL_TIME, pace.text(self.steps_behind), [], value=pace.real_time_factor)
        else:
            self.get_logger().info(pace.text(self.steps_behind))

    def advance(self, steps: int) -> None:
        """Step the engine ``steps`` times, applying the held input; rollbacks and interference become events."""
        for _ in range(steps):
            take_each_waiting(self._hand_pose_input)
            self.apply_replay_inputs()
            for part in self.hand.apply(self.clock.origin_s):
                self.get_logger().warning(f"hand spring on {part!r} older than spring_timeout_s "
                                          f"{self.hand.spring_timeout_s:g} s: no hand force", throttle_duration_sec=5.0)
            result = self.engine.step(1)
            self.steps_done += 1
            if self.engine.mode == "geometric":
                for start in self.interference.update(self.engine, self.hand.targets):
                    self.event(AssemblyEvent.KIND_INTERFERENCE, start.text(), [start.part, start.other], value=start.depth_m)
            if result.rolled_back:
                self.event(AssemblyEvent.KIND_ROLLBACK, f"rolled back: {result.message}", list(result.parts))
                self.hand.drop(result.parts)

    def apply_replay_inputs(self) -> None:
        """Feed the recorded inputs whose time has come, in their recorded order."""
        if not self.replay:
            return
        for message in self.replay.pop_due(self.clock.scene_time_s(self.engine.time)):
            if isinstance(message, JointSpecArray):
                self.on_joint_specs(message)
            elif isinstance(message, HandSpring):
                self.handle_spring(message)
            else:
                self.handle_wrench(message)

    # --- outputs -----------------------------------------------------------------------------
    def publish_states(self) -> tuple[Time, PartOutputs]:
        """The part states now (stamp and outputs returned for the other outputs of a tick)."""
        stamp = seconds_to_time(self.clock.scene_time_s(self.engine.time))
        outputs = self.engine.part_outputs()
        self.state_publisher.publish(states_cdr(stamp, outputs, self.hand.wrenches.keys() | self.hand.springs.keys()))
        self.last_states_stamp = stamp
        self.hand_moved = False  # this state answers every input taken so far (a tick's too)
        return stamp, outputs

    def publish_outputs(self, with_states: bool = True) -> None:
        """A tick's outputs: the part states (unless ``with_states`` is false), the contacts and /clock at their
        rates, the markers at theirs."""
        if with_states:
            stamp, outputs = self.publish_states()
        else:
            stamp, outputs = seconds_to_time(self.clock.scene_time_s(self.engine.time)), None
        if self.publishes % self.publishes_per_contacts == 0:  # the first publish classifies them
            self.contacts = self.engine.contacts()
            if self.contacts.changed:
                self.contact_publisher.publish(contact_message(self.contacts.records, stamp))
        self.publishes += 1
        if self.clock_publisher is not None:
            self.clock_publisher.publish(Clock(clock=stamp))
        if self.engine.time - self.last_markers_s >= self.markers_period_s:
            self.last_markers_s = self.engine.time
            if outputs is None:  # a tick without states of its own
                outputs = self.engine.part_outputs()
            self.marker_publisher.publish(markers_message(
                stamp, self.scene.parts, self.mesh_uris, outputs, self.engine, self.contacts.records, self.hand.drag_lines_m()))

    def event(self, kind: int, message: str, parts: list[str], value: float = math.nan) -> None:
        stamp = seconds_to_time(self.clock.scene_time_s(self.engine.time))
        self.event_publisher.publish(event_message(stamp, kind, self.get_name(), message, parts, value))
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
