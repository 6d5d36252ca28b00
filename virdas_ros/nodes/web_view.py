"""Web view node: the session live in a browser (viser), optionally a virtual hand driver and a Foxglove live server."""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from virdas_msgs.msg import (
    AssemblyEvent, ContactConstraintArray, GraspState, HandWrench, JointSpecArray, PartStateArray, StiffnessState,
)
from virdas_ros.core.errors import InputError
from virdas_ros.core.grasp import DEFAULT_JOINT_NAMES, GraspDetector
from virdas_ros.ros.conversions import array_to_point, array_to_quaternion, point_to_array, pose_matrix, quaternion_to_array
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.parameters import declare_number
from virdas_ros.ros.subscriptions import PolledStreams, take_newest
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS,
    EVENT_QOS,
    GLOVE_GRASP,
    GLOVE_JOINT_STATES,
    HAND_POSE,
    HAND_WRENCH,
    JOINT_SPECS,
    LATCHED_QOS,
    PART_CONTACTS,
    PART_STATES,
    SCENE_FRAME,
    STIFFNESS_STATE,
    STREAM_QOS,
)
from virdas_ros.view.model import (
    EventQueue,
    NewestSlot,
    StiffnessView,
    VirtualHand,
    event_line,
    glove_positions_rad,
    joint_glyph,
)

if TYPE_CHECKING:
    from virdas_ros.view.foxglove_live import FoxgloveLive

# The view wants the newest state only: best effort, depth 1. A best-effort reader of a reliable
# writer asks for no acknowledgements and no repairs, so the publishers never wait for the view; and
# a depth-1 reader that nobody takes from keeps the newest sample, dropping the older ones unread.
STREAMS = {  # topic: (type, slot name)
    PART_STATES: (PartStateArray, "parts"),
    PART_CONTACTS: (ContactConstraintArray, "contacts"),
    HAND_POSE: (PoseStamped, "hand"),
    HAND_WRENCH: (HandWrench, "wrench"),
    STIFFNESS_STATE: (StiffnessState, "stiffness"),
}


def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class WebViewNode(Node):
    """Serves the scene on ``http://host:port/``; see docs/web-view.md for every parameter."""

    def __init__(self, *, context=None, node_name: str = "web_view", **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        try:
            from virdas_ros.physics.scene_loader import load_scene

            scene_path = self.declare_parameter("scene", "").value
            if not scene_path:
                raise InputError("parameter scene must name a scene YAML file")
            self.scene = load_scene(scene_path)
            self.host = str(self.declare_parameter("host", "127.0.0.1").value)
            port = int(self.declare_parameter("port", 8080).value)
            self.max_rate_hz = declare_number(self, "max_rate_hz", 30.0)
            if not (math.isfinite(self.max_rate_hz) and 0.0 < self.max_rate_hz <= 240.0):
                raise InputError(f"parameter max_rate_hz must be in (0, 240], got {self.max_rate_hz}")
            self.frame_id = str(self.declare_parameter("frame_id", SCENE_FRAME).value)
            virtual_hand = bool(self.declare_parameter("virtual_hand", False).value)
            foxglove = bool(self.declare_parameter("foxglove", False).value)
            foxglove_port = int(self.declare_parameter("foxglove_port", 8765).value)
            self.hand = self._declare_virtual_hand() if virtual_hand else None
        except (ParameterException, NameValidationException) as error:
            raise InputError(f"{self.get_name()}: {error}") from None
        for value, name in ((port, "port"), (foxglove_port, "foxglove_port")):
            if not 0 <= value <= 65535:
                raise InputError(f"parameter {name} must be a TCP port (0 to 65535), got {value}")

        # The streams (part states and contacts, hand pose, wrench and stiffness: 100 to 1000 messages a
        # second each) are taken by the view's thread, the newest once per frame, never by an executor:
        # however fast they come, the view converts at most max_rate_hz messages a second of each.
        self._streams = PolledStreams(self)
        self.streams = {name: self._streams.subscribe(message_type, topic) for topic, (message_type, name) in STREAMS.items()}
        self.slots = {"joints": NewestSlot()}
        self.event_queue = EventQueue()
        self.events_received = 0
        self.create_subscription(JointSpecArray, JOINT_SPECS, self.slots["joints"].put, LATCHED_QOS)
        self.create_subscription(AssemblyEvent, ASSEMBLY_EVENTS, self._on_event, EVENT_QOS)

        from virdas_ros.view.viser_view import ViserSessionView

        self.view = ViserSessionView(self.scene, host=self.host, port=port, virtual_hand=self.hand)
        self.foxglove = None
        if foxglove:
            from virdas_ros.view.foxglove_live import FoxgloveLive

            self.foxglove = FoxgloveLive(self.scene, host=self.host, port=foxglove_port)
        self._seen = {name: 0 for name in self.slots}
        self._sim_time_s = 0.0
        self._first_stamp_s: float | None = None
        self.frames_pushed = 0
        self.push_errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._push_loop, name="web_view_push", daemon=True)
        self._thread.start()
        self.get_logger().info(f"web view of {self.scene.spec.name} at {self.view.url}"
                               + (" (virtual hand: drag the gizmo, G grasps)" if self.hand else "")
                               + (f"; Foxglove live at ws://{self.host}:{self.foxglove.port}" if self.foxglove else ""))

    # -- the virtual hand, a driver like the tracker and glove drivers -----------------------

    def _declare_virtual_hand(self) -> VirtualHand:
        start = self.declare_parameter("hand_start_m", [0.0]).value
        if len(start) != 3:
            movable = [part for part in self.scene.parts if not part.spec.fixed]
            first = (movable or list(self.scene.parts))[0].spec.part2world
            start = first[:3, 3]  # at the first movable part: one key press grasps it
        hand = VirtualHand(start)
        self.hand_rate_hz = declare_number(self, "hand_rate_hz", 100.0)
        if not (math.isfinite(self.hand_rate_hz) and self.hand_rate_hz > 0.0):
            raise InputError(f"parameter hand_rate_hz must be finite and > 0, got {self.hand_rate_hz}")
        self.glove_joint_names = tuple(self.declare_parameter("joint_names", list(DEFAULT_JOINT_NAMES)).value)
        self.open_rad = declare_number(self, "open_rad", 0.1)
        self.closed_rad = declare_number(self, "closed_rad", 1.4)
        self.detector = GraspDetector(close_threshold_rad=declare_number(self, "close_threshold_rad", 1.0),
                                      open_threshold_rad=declare_number(self, "open_threshold_rad", 0.6))
        if not self.detector.flexion_rad(self.glove_joint_names,
                                         glove_positions_rad(True, len(self.glove_joint_names), self.open_rad,
                                                             self.closed_rad)) >= self.detector.close_threshold_rad:
            raise InputError(f"closed_rad {self.closed_rad} does not reach close_threshold_rad "
                             f"{self.detector.close_threshold_rad}: the hand could never grasp")
        self.pose_publisher = self.create_publisher(PoseStamped, HAND_POSE, STREAM_QOS)
        self.joint_publisher = self.create_publisher(JointState, GLOVE_JOINT_STATES, STREAM_QOS)
        self.grasp_publisher = self.create_publisher(GraspState, GLOVE_GRASP, STREAM_QOS)
        self.hand_published = 0
        self.create_timer(1.0 / self.hand_rate_hz, self._publish_hand)
        return hand

    def _publish_hand(self) -> None:
        if self.hand is None:  # the timer is made with the virtual hand
            raise RuntimeError("web view: the hand timer runs without a virtual hand")
        position_m, quaternion_xyzw, grasping = self.hand.sample()
        stamp = self.get_clock().now().to_msg()
        pose = PoseStamped()
        pose.header.stamp = stamp
        pose.header.frame_id = self.frame_id
        pose.pose.position = array_to_point(position_m)
        pose.pose.orientation = array_to_quaternion(quaternion_xyzw)
        positions_rad = glove_positions_rad(grasping, len(self.glove_joint_names), self.open_rad, self.closed_rad)
        flexion_rad = self.detector.flexion_rad(self.glove_joint_names, positions_rad)
        joints = JointState()
        joints.header.stamp = stamp
        joints.header.frame_id = "virtual_glove"
        joints.name = list(self.glove_joint_names)
        joints.position = [float(v) for v in positions_rad]
        grasp = GraspState()
        grasp.header = joints.header
        grasp.grasping = self.detector.update(flexion_rad)
        grasp.flexion_rad = flexion_rad
        grasp.close_threshold_rad = self.detector.close_threshold_rad
        grasp.open_threshold_rad = self.detector.open_threshold_rad
        self.pose_publisher.publish(pose)
        self.joint_publisher.publish(joints)
        self.grasp_publisher.publish(grasp)
        self.hand_published += 1

    # -- inputs: stored, nothing else (the executor never waits for the browser) ---------------

    def _on_event(self, message: AssemblyEvent) -> None:
        self.events_received += 1
        self.event_queue.put(message)

    # -- the view's thread ---------------------------------------------------------------

    def _push_loop(self) -> None:
        period_s = 1.0 / self.max_rate_hz
        next_s = time.monotonic()
        while not self._stop.is_set():
            next_s += period_s
            try:
                self.push_once()
            except Exception as error:  # a browser gone mid-send must not end the view
                self.push_errors += 1
                self.get_logger().warning(f"view update failed (#{self.push_errors}): {error}",
                                          throttle_duration_sec=5.0)
            next_s = max(next_s, time.monotonic())  # late: skip ahead, never burst to catch up
            self._stop.wait(max(0.0, next_s - time.monotonic()))

    def _take(self, name: str):
        """The newest message of a stream or of a slot since the last frame, or None."""
        subscription = self.streams.get(name)
        if subscription is None:
            self._seen[name], value = self.slots[name].take(self._seen[name])
            return value
        try:
            return take_newest(subscription)
        except Exception:
            if self.context.ok():
                raise
            return None  # stopping: the context is shut down (SIGINT) before the node is destroyed

    def push_once(self) -> None:
        """Turn the newest messages into one view frame and draw it (the view's thread)."""
        from virdas_ros.view.viser_view import ViewFrame

        frame = ViewFrame()
        parts = self._take("parts")
        if parts is not None:
            if self._first_stamp_s is None:
                self._first_stamp_s = _stamp_s(parts.header.stamp)
            # Session time from the first part state seen: a replay's clock is the recording's
            # absolute time, live sessions the wall clock's.
            frame.sim_time_s = _stamp_s(parts.header.stamp) - self._first_stamp_s
            frame.parts = [(s.name, point_to_array(s.pose.position), quaternion_to_array(s.pose.orientation),
                            point_to_array(s.com), s.grasped, s.constrained) for s in parts.parts]
        hand = self._take("hand")
        if hand is not None:
            frame.hand = (point_to_array(hand.pose.position), quaternion_to_array(hand.pose.orientation))
        wrench = self._take("wrench")
        if wrench is not None:
            frame.held_part = wrench.part
        contacts = self._take("contacts")
        if contacts is not None:
            frame.contacts = (np.array([point_to_array(c.position) for c in contacts.contacts]).reshape(-1, 3),
                              np.array([point_to_array(c.normal) for c in contacts.contacts]).reshape(-1, 3))
        joints = self._take("joints")
        if joints is not None:
            frame.joints = [joint_glyph(
                j.name, j.type, j.parent, np.eye(4), point_to_array(j.axis_point), point_to_array(j.axis_direction),
                point_to_array(j.plane_point), point_to_array(j.plane_normal), point_to_array(j.center),
                _child2parent(j)) for j in joints.joints]
        stiffness = self._take("stiffness")
        if stiffness is not None:
            frame.stiffness = StiffnessView(
                stiffness.part, stiffness.grasped, stiffness.constrained, stiffness.force_stiffness_n_per_m,
                stiffness.torque_stiffness_nm_per_rad, stiffness.clamp_active, stiffness.displacement_ratio,
                stiffness.rotation_ratio, stiffness.band, stiffness.rotation_band, stiffness.force_n,
                stiffness.torque_nm, stiffness.hard_to_assemble)
        events = self.event_queue.drain()
        if frame.sim_time_s is not None:
            self._sim_time_s = frame.sim_time_s
        # Events are listed at the session time of their arrival, the Parts panel's clock: the
        # nodes stamp them on different clocks (the hand's, the physics').
        frame.events = [event_line(self._sim_time_s, e.kind, list(e.parts), list(e.constraints), e.joint_type,
                                   e.value, e.message) for e in events]
        self.view.push(frame)
        if self.foxglove is not None:
            self._push_foxglove(self.foxglove, {PART_STATES: parts, PART_CONTACTS: contacts, HAND_POSE: hand, HAND_WRENCH: wrench,
                                 JOINT_SPECS: joints, STIFFNESS_STATE: stiffness}, events, frame)
        self.frames_pushed += 1

    def _push_foxglove(self, foxglove: FoxgloveLive, newest: dict, events: list, frame) -> None:
        """The same topics as CDR (the newest of each stream, every event) and the parts' frames."""
        from rclpy.serialization import serialize_message

        now_ns = time.time_ns()
        messages = [(topic, message) for topic, message in newest.items() if message is not None]
        messages += [(ASSEMBLY_EVENTS, event) for event in events]
        for topic, message in messages:
            foxglove.log(topic, _type_name(message), serialize_message(message), now_ns)
        if frame.parts is not None:
            foxglove.log_parts(frame.parts, now_ns)  # wall time, as every message here: a live source

    def destroy_node(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.view.stop()
        if self.foxglove is not None:
            self.foxglove.stop()
        self._streams.destroy()
        message = f"web view stopped: {self.frames_pushed} frames pushed, {self.push_errors} failed"
        if self.hand is not None:
            message += f", {self.hand_published} hand poses published"
        if self.context.ok():
            self.get_logger().info(message)
        else:  # stopped by a signal: the context is shut down, and a log line could not go to /rosout
            print(f"[INFO] [{time.time():.9f}] [{self.get_name()}]: {message}", file=sys.stderr, flush=True)
        super().destroy_node()


def _type_name(message) -> str:
    """``pkg/msg/Name`` of a message instance (the schema name Foxglove expects)."""
    return f"{type(message).__module__.split('.')[0]}/msg/{type(message).__name__}"


def _child2parent(joint) -> np.ndarray:
    """A joint spec's child pose in its parent's frame (4, 4); the identity where the spec leaves it unset."""
    child2parent = pose_matrix(joint.child2parent)
    return np.eye(4) if child2parent is None else child2parent


def main(args: list[str] | None = None) -> int:
    return run_node(WebViewNode, args)


if __name__ == "__main__":
    sys.exit(main())
