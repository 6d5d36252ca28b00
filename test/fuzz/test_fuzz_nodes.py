"""Every node's subscriptions under malformed messages: the node survives, rejects what is bad, keeps its state, still works.

Each test starts one node in-process on a private domain and wraps its subscription callbacks
with a counter, so that a test knows when a hostile message has been handled (no sleeps). Per
example: snapshot the node's state, deliver one hostile message, check that an invalid one left
the state as it was, then send a normal input and wait for the normal output. A crash in a
callback propagates out of the executor and fails the test with the falsifying message.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, TransformStamped, Vector3, Wrench
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from _hostile import COUNTS, fuzz_settings
from virdas_msgs.msg import GraspState, HandWrench, JointSpec, JointSpecArray, PartState, PartStateArray
from virdas_ros.core.geometry import QUATERNION_NORM_TOLERANCE
from virdas_ros.nodes.constraint_manager import ConstraintManagerNode
from virdas_ros.nodes.glove_driver import GloveDriver
from virdas_ros.nodes.physics import PhysicsNode
from virdas_ros.ros.conversions import seconds_to_time as _stamp
from virdas_ros.nodes.stiffness_controller import StiffnessControllerNode
from virdas_ros.nodes.tracker_driver import TrackerDriver
from virdas_ros.ros import topics

SCENE = str(Path(__file__).resolve().parents[2] / "scenes" / "peg_in_hole.yaml")
EXAMPLES = 60


def node_fuzz_settings(max_examples: int = EXAMPLES):
    """Like fuzz_settings, without shrinking: each example costs round trips, the failing message is printed anyway."""
    return settings(fuzz_settings(max_examples), phases=[Phase.explicit, Phase.reuse, Phase.generate])

# -- strategies -----------------------------------------------------------------------------

EDGE_FLOATS = [math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, 5e-324, 0.0, -0.0, 1e6, -1.0]
hostile_floats = st.one_of(st.sampled_from(EDGE_FLOATS), st.floats(allow_nan=True, allow_infinity=True),
                           st.floats(-2.0, 2.0))
int32 = st.integers(-(2**31), 2**31 - 1)
uint32 = st.integers(0, 2**32 - 1)
stamps = st.builds(Time, sec=st.one_of(st.sampled_from([0, -1, 1, 2**31 - 1, -(2**31)]), int32),
                   nanosec=st.one_of(st.sampled_from([0, 999_999_999, 1_000_000_000, 2**32 - 1]), uint32))
names = st.one_of(st.sampled_from(["", "peg", "block", "world", "ghost", "peg ", "PEG", "peg\x00", "ü" * 40]),
                  st.text(max_size=20))
frames = st.one_of(st.sampled_from(["", "world", "map", "peg", "/world", "world\n"]), st.text(max_size=12))


@st.composite
def quaternions(draw) -> Quaternion:
    """Unit, nearly unit, zero, huge and non-finite quaternions."""
    kind = draw(st.sampled_from(["unit", "near", "scaled", "zero", "hostile"]))
    if kind in ("unit", "near", "scaled"):
        q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
        q = q / np.linalg.norm(q) if np.linalg.norm(q) > 1e-3 else np.array([0.0, 0.0, 0.0, 1.0])
        q = q * {"unit": 1.0, "near": 1.0 + draw(st.floats(-0.05, 0.05)), "scaled": draw(hostile_floats)}[kind]
        return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
    if kind == "zero":
        return Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)
    return Quaternion(x=draw(hostile_floats), y=draw(hostile_floats), z=draw(hostile_floats), w=draw(hostile_floats))


points = st.builds(Point, x=hostile_floats, y=hostile_floats, z=hostile_floats)
vectors = st.builds(Vector3, x=hostile_floats, y=hostile_floats, z=hostile_floats)
poses = st.builds(Pose, position=points, orientation=quaternions())


def pose_is_valid(pose: Pose, tolerance: float) -> bool | None:
    """True: finite with a unit quaternion; False: must be rejected; None: within the rounding band."""
    values = np.array([pose.position.x, pose.position.y, pose.position.z,
                       pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
    if not np.all(np.isfinite(values)):
        return False
    with np.errstate(over="ignore"):
        norm = float(np.linalg.norm(values[3:]))
    if abs(norm - 1.0) > 1.01 * tolerance:
        return False
    return True if abs(norm - 1.0) < 0.99 * tolerance else None


def wire(text: str) -> str:
    """A string as a subscriber gets it: the middleware cuts it at the first NUL ('peg\\x00' arrives as 'peg')."""
    return text.split("\x00", 1)[0]


def finite(*vectors_: Vector3 | Point) -> bool:
    return all(math.isfinite(v) for vector in vectors_ for v in (vector.x, vector.y, vector.z))


# -- harness --------------------------------------------------------------------------------

class Handled:
    """Counts the callbacks a node has run per topic (its subscriptions' callbacks, wrapped)."""

    def __init__(self, node) -> None:
        self.counts: dict[str, int] = {}
        for subscription in node.subscriptions:
            topic = subscription.topic_name
            self.counts[topic] = 0
            subscription.callback = self._wrap(topic, subscription.callback)

    def _wrap(self, topic, callback):
        def counted(message):
            try:
                return callback(message)
            finally:
                self.counts[topic] += 1
        return counted


def deliver_part_states(graph, node, publisher, message, attempts: int = 4) -> None:
    """Publish part states until the stiffness controller has taken one more array (it polls them when it reads them)."""
    before = node.states.received

    def taken() -> bool:
        node.part_states  # noqa: B018 -- a read takes what is waiting
        return node.states.received > before
    for _ in range(attempts):
        publisher.publish(message)
        if graph.spin_until(taken, 2.0):
            return
    raise AssertionError(f"{publisher.topic_name}: the node did not take the message")


def deliver(graph, handled: Handled, publisher, message, attempts: int = 4) -> None:
    """Publish ``message`` until the node has handled one more message on that topic."""
    topic = publisher.topic_name
    before = handled.counts[topic]
    for _ in range(attempts):
        publisher.publish(message)
        if graph.spin_until(lambda: handled.counts[topic] > before, 2.0):
            return
    raise AssertionError(f"{topic}: the node did not handle the message")


class Bench:
    """What a fuzz test needs, with a short repr (hypothesis prints its arguments on failure)."""

    def __init__(self, **items) -> None:
        self.__dict__.update(items)

    def __repr__(self) -> str:
        return f"Bench({', '.join(self.__dict__)})"


def new_since(messages: list, count: int, match) -> list:
    return [m for m in messages[count:] if match(m)]


def wait_matched(graph, *publishers) -> None:
    assert graph.spin_until(lambda: all(p.get_subscription_count() > 0 for p in publishers), 10.0)


# -- tracker relay --------------------------------------------------------------------------

RELAY_TYPES = {"PoseStamped": PoseStamped, "TransformStamped": TransformStamped}


def relay_bench(ros_graph, input_type: str) -> Bench:
    """A relaying tracker driver taking ``input_type`` on /mocap/input, a publisher to it and a listener on /hand/pose."""
    driver = ros_graph.add_node(TrackerDriver(context=ros_graph.context, parameter_overrides=[
        Parameter("source", value="relay"), Parameter("input_topic", value="/mocap/input"),
        Parameter("input_type", value=input_type), Parameter("stamp_source", value="device")]))
    helper = ros_graph.create_node("fuzzer")
    received: list[PoseStamped] = []
    helper.create_subscription(PoseStamped, topics.HAND_POSE, received.append, topics.STREAM_QOS)
    publisher = helper.create_publisher(RELAY_TYPES[input_type], "/mocap/input", 10)
    wait_matched(ros_graph, publisher, driver.publisher)
    return Bench(graph=ros_graph, driver=driver, handled=Handled(driver), publisher=publisher, received=received,
                 input_type=input_type, probes=0)


def relay_message(input_type: str, pose: Pose, frame_id: str = "", stamp: Time | None = None,
                  child_frame_id: str = ""):
    """``pose`` as the relay's input type: a PoseStamped, or a TransformStamped describing it."""
    if input_type == "PoseStamped":
        message = PoseStamped(pose=pose)
    else:
        message = TransformStamped(child_frame_id=child_frame_id)
        message.transform.translation = Vector3(x=pose.position.x, y=pose.position.y, z=pose.position.z)
        message.transform.rotation = pose.orientation
    message.header.frame_id, message.header.stamp = frame_id, stamp or Time()
    return message


def check_relay(bench: Bench, message, pose: Pose, rejected_key: str) -> None:
    """Deliver one hostile message: rejected (counted, nothing published) or relayed, nothing
    non-finite ever out, and a normal pose still comes out as it went in."""
    graph, driver, handled, publisher, received = bench.graph, bench.driver, bench.handled, bench.publisher, bench.received
    published, rejected = driver.published_count, driver.rejected_count
    deliver(graph, handled, publisher, message)
    valid = pose_is_valid(pose, QUATERNION_NORM_TOLERANCE)
    if valid is False:
        COUNTS[rejected_key] += 1
        assert (driver.published_count, driver.rejected_count) == (published, rejected + 1)
    elif valid is True:
        assert (driver.published_count, driver.rejected_count) == (published + 1, rejected)
    for out in received:
        assert finite(out.pose.position, out.pose.orientation), out  # nothing non-finite ever goes out
    bench.probes += 1
    # unique nanosec: tells the answer from a late hostile output
    good = relay_message(bench.input_type, Pose(position=Point(x=0.25), orientation=Quaternion(w=1.0)),
                         stamp=Time(sec=7, nanosec=bench.probes))
    count = len(received)
    deliver(graph, handled, publisher, good)
    assert graph.spin_until(lambda: new_since(received, count, lambda m: m.header.stamp == good.header.stamp), 5.0)
    answer = new_since(received, count, lambda m: m.header.stamp == good.header.stamp)[0]
    assert answer.pose.position.x == pytest.approx(0.25) and answer.pose.orientation.w == pytest.approx(1.0)


@pytest.fixture
def tracker(ros_graph):
    return relay_bench(ros_graph, "PoseStamped")


@pytest.fixture
def transform_tracker(ros_graph):
    return relay_bench(ros_graph, "TransformStamped")


@node_fuzz_settings()
@given(pose=poses, frame_id=frames, stamp=stamps)
def test_tracker_relay_rejects_bad_poses_and_keeps_relaying(tracker, pose, frame_id, stamp) -> None:
    COUNTS["node: tracker relay (PoseStamped)"] += 1
    check_relay(tracker, relay_message("PoseStamped", pose, frame_id, stamp), pose,
                "node: tracker relay, of which must be rejected")


@node_fuzz_settings()
@given(pose=poses, frame_id=frames, child_frame_id=frames, stamp=stamps)
def test_tracker_transform_relay_rejects_bad_transforms_and_keeps_relaying(
        transform_tracker, pose, frame_id, child_frame_id, stamp) -> None:
    COUNTS["node: tracker relay (TransformStamped)"] += 1
    check_relay(transform_tracker, relay_message("TransformStamped", pose, frame_id, stamp, child_frame_id), pose,
                "node: transform relay, of which must be rejected")


# -- glove relay ----------------------------------------------------------------------------

@pytest.fixture
def glove(ros_graph):
    driver = ros_graph.add_node(GloveDriver(context=ros_graph.context, parameter_overrides=[
        Parameter("source", value="relay"), Parameter("input_topic", value="/glove/raw")]))
    helper = ros_graph.create_node("fuzzer")
    grasps: list[GraspState] = []
    joints: list[JointState] = []
    helper.create_subscription(GraspState, topics.GLOVE_GRASP, grasps.append, topics.STREAM_QOS)
    helper.create_subscription(JointState, topics.GLOVE_JOINT_STATES, joints.append, topics.STREAM_QOS)
    publisher = helper.create_publisher(JointState, "/glove/raw", 10)
    wait_matched(ros_graph, publisher, driver.grasp_publisher, driver.joint_publisher)
    return Bench(graph=ros_graph, driver=driver, handled=Handled(driver), publisher=publisher, grasps=grasps,
                 joints=joints)


joint_states = st.integers(0, 6).flatmap(lambda n: st.builds(
    JointState,
    name=st.one_of(st.lists(names, min_size=n, max_size=n), st.lists(names, max_size=8)),
    position=st.one_of(st.lists(hostile_floats, min_size=n, max_size=n), st.lists(hostile_floats, max_size=8)),
    velocity=st.one_of(st.just([]), st.lists(hostile_floats, max_size=8)),
    effort=st.one_of(st.just([]), st.lists(hostile_floats, max_size=8)),
))


@node_fuzz_settings()
@given(message=joint_states, stamp=stamps)
def test_glove_relay_rejects_bad_joint_states_and_keeps_relaying(glove, message, stamp) -> None:
    graph, driver, handled, publisher, grasps, joints = (
        glove.graph, glove.driver, glove.handled, glove.publisher, glove.grasps, glove.joints)
    COUNTS["node: glove relay (JointState)"] += 1
    message.header.stamp = stamp
    published, grasping = driver.published_count, driver.detector.grasping
    deliver(graph, handled, publisher, message)
    if len(message.name) != len(message.position) or not all(math.isfinite(v) for v in message.position):
        COUNTS["node: glove relay, of which must be rejected"] += 1
        assert driver.published_count == published and driver.detector.grasping == grasping
    for out in grasps:
        assert math.isfinite(out.flexion_rad), out
    # still working: an open hand gives a joint state and grasp false
    count, joint_count = len(grasps), len(joints)
    deliver(graph, handled, publisher, JointState(name=["index", "middle"], position=[0.1, 0.123]))
    assert graph.spin_until(lambda: new_since(joints, joint_count, lambda m: list(m.name) == ["index", "middle"]
                                              and list(m.position) == pytest.approx([0.1, 0.123], abs=1e-12)), 5.0)
    assert graph.spin_until(lambda: new_since(grasps, count, lambda m: m.flexion_rad == pytest.approx(0.1115)), 5.0)
    assert new_since(grasps, count, lambda m: m.flexion_rad == pytest.approx(0.1115))[0].grasping is False


# -- constraint manager ---------------------------------------------------------------------

PEG_SEATED = (0.0, 0.0, 0.025)  # peg axis on the hole axis, its end face on the hole bottom
PEG_AWAY = (0.05, 0.0, 0.1)     # well clear of the hole: both relations released


@pytest.fixture
def manager(ros_graph):
    node = ros_graph.add_node(ConstraintManagerNode(context=ros_graph.context, parameter_overrides=[
        Parameter("scene", value=SCENE), Parameter("update_rate_hz", value=0.0)]))
    helper = ros_graph.create_node("fuzzer")
    specs: list[JointSpecArray] = []
    helper.create_subscription(JointSpecArray, topics.JOINT_SPECS, specs.append, topics.LATCHED_QOS)
    states = helper.create_publisher(PartStateArray, topics.PART_STATES, topics.STREAM_QOS)
    wrenches = helper.create_publisher(HandWrench, topics.HAND_WRENCH, topics.STREAM_QOS)
    wait_matched(ros_graph, states, wrenches)
    assert ros_graph.spin_until(lambda: specs, 10.0)
    return Bench(graph=ros_graph, node=node, handled=Handled(node), states=states, wrenches=wrenches, specs=specs)


def part_states(stamp_s: float, **positions) -> PartStateArray:
    message = PartStateArray()
    message.header.stamp = _stamp(stamp_s)
    message.header.frame_id = "world"
    for name, (x, y, z) in positions.items():
        state = PartState(name=name)
        state.pose.position = Point(x=x, y=y, z=z)
        state.pose.orientation.w = 1.0
        message.parts.append(state)
    return message


def manager_state(node) -> tuple:
    return (sorted((k, v.joint) for k, v in node._live.capture.joints.items()),
            {k: (np.array(v[0]).tolist(), np.array(v[1]).tolist()) if isinstance(v, tuple) else np.array(v).tolist()
             for k, v in node._live.capture.part2scene.items()},
            {k: v.tolist() for k, v in node._force_world_n.items()})


hostile_part_arrays = st.builds(
    PartStateArray,
    parts=st.lists(st.builds(PartState, name=names, pose=poses, com=points, fixed=st.booleans(),
                             constrained=st.booleans()), max_size=4))
hostile_wrenches = st.builds(HandWrench, wrench=st.builds(Wrench, force=vectors, torque=vectors))


@node_fuzz_settings()
@given(kind=st.sampled_from(["states", "states", "wrench"]), states=hostile_part_arrays, wrench=hostile_wrenches,
       frame_id=frames, part=names, stamp=stamps)
def test_constraint_manager_rejects_bad_states_and_wrenches_and_keeps_capturing(
        manager, kind, states, wrench, frame_id, part, stamp) -> None:
    graph, node, handled, states_pub, wrench_pub, specs = (
        manager.graph, manager.node, manager.handled, manager.states, manager.wrenches, manager.specs)
    COUNTS["node: constraint manager (PartStateArray, HandWrench)"] += 1
    before = manager_state(node)
    if kind == "states":
        states.header.stamp, states.header.frame_id = stamp, frame_id
        deliver(graph, handled, states_pub, states)
        known = [s for s in states.parts if wire(s.name) in node._known_parts]
        if not known or any(pose_is_valid(s.pose, QUATERNION_NORM_TOLERANCE) is False for s in known):
            COUNTS["node: constraint manager, of which must be rejected"] += 1
            assert manager_state(node)[:2] == before[:2]  # joints and poses untouched
    else:
        wrench.header.stamp, wrench.part = stamp, part
        deliver(graph, handled, wrench_pub, wrench)
        if wire(part) in node._known_parts and not (finite(wrench.wrench.force) and finite(wrench.wrench.torque)):
            COUNTS["node: constraint manager, of which must be rejected"] += 1
            assert manager_state(node) == before  # a non-finite wrench changes nothing
    # still working: no force, seat the peg (a joint forms), take it away (the joint goes)
    deliver(graph, handled, wrench_pub, HandWrench())
    deliver(graph, handled, states_pub, part_states(100.0, block=(0.0, 0.0, 0.0), peg=PEG_SEATED))
    assert graph.spin_until(lambda: [j.type for j in specs[-1].joints] == ["revolute"], 5.0), specs[-1]
    deliver(graph, handled, states_pub, part_states(101.0, block=(0.0, 0.0, 0.0), peg=PEG_AWAY))
    assert graph.spin_until(lambda: specs[-1].joints == [], 5.0), specs[-1]
    push = HandWrench()
    push.part, push.wrench.force.z = "peg", -0.5  # a gentle push the next hostile input must not erase
    deliver(graph, handled, wrench_pub, push)
    assert manager_state(node)[2] == {"peg": [0.0, 0.0, -0.5]}


# -- stiffness controller -------------------------------------------------------------------

HAND_AT_PEG = (0.0, 0.0, 0.045)


class StiffnessRig:
    def __init__(self, graph, tmp_path) -> None:
        self.graph = graph
        self.node = graph.add_node(StiffnessControllerNode(context=graph.context, parameter_overrides=[
            Parameter("scene", value=SCENE), Parameter("experience_table", value=str(tmp_path / "table.json")),
            Parameter("tracker_timeout_s", value=60.0)]))
        helper = graph.create_node("fuzzer")
        self.hand_pub = helper.create_publisher(PoseStamped, topics.HAND_POSE, topics.STREAM_QOS)
        self.glove_pub = helper.create_publisher(GraspState, topics.GLOVE_GRASP, topics.STREAM_QOS)
        self.parts_pub = helper.create_publisher(PartStateArray, topics.PART_STATES, topics.STREAM_QOS)
        self.joints_pub = helper.create_publisher(JointSpecArray, topics.JOINT_SPECS, topics.LATCHED_QOS)
        self.wrenches: list[HandWrench] = []
        helper.create_subscription(HandWrench, topics.HAND_WRENCH, self.wrenches.append, topics.STREAM_QOS)
        wait_matched(graph, self.hand_pub, self.glove_pub, self.parts_pub, self.joints_pub, self.node.wrench_publisher)
        self.handled = Handled(self.node)
        self.t_s = 10.0

    def parts(self) -> None:
        message = part_states(self.t_s, block=(0.0, 0.0, 0.0), peg=(0.0, 0.0, 0.04))
        message.parts[0].fixed = True
        message.parts[0].com = Point(x=0.0, y=0.0, z=0.0075)
        message.parts[1].com = Point(x=0.0, y=0.0, z=0.04)
        deliver_part_states(self.graph, self.node, self.parts_pub, message)

    def hand(self, position=HAND_AT_PEG) -> HandWrench:
        self.t_s += 0.001
        message = PoseStamped()
        message.header.stamp, message.header.frame_id = _stamp(self.t_s), "world"
        message.pose.position = Point(x=position[0], y=position[1], z=position[2])
        message.pose.orientation.w = 1.0
        return self.send_hand(message)

    def send_hand(self, message: PoseStamped) -> HandWrench:
        """Deliver a hand pose and return its one wrench (stamped like it); every earlier output has arrived."""
        stamp = message.header.stamp
        before = len(new_since(self.wrenches, 0, lambda w: w.header.stamp == stamp))
        deliver(self.graph, self.handled, self.hand_pub, message)
        assert self.graph.spin_until(
            lambda: len(new_since(self.wrenches, 0, lambda w: w.header.stamp == stamp)) > before, 5.0)
        matching = new_since(self.wrenches, 0, lambda w: w.header.stamp == stamp)
        assert len(matching) == before + 1, "exactly one wrench per hand pose"
        return matching[-1]

    def grasp(self) -> None:
        self.parts()
        self.hand()
        for offset_s, grasping in ((0.0002, False), (0.0003, True)):
            message = GraspState(grasping=grasping)
            message.header.stamp = _stamp(self.t_s + offset_s)
            releases = self.node.held is not None and not grasping
            deliver(self.graph, self.handled, self.glove_pub, message)
            if releases:  # the release wrench: wait for it, so that no output is in flight afterwards
                assert self.graph.spin_until(
                    lambda: new_since(self.wrenches, 0, lambda w: w.header.stamp == message.header.stamp), 5.0)
        assert self.node.held == "peg"

    def state(self) -> tuple:
        hand = None if self.node.hand is None else (self.node.hand[0].tolist(), self.node.hand[1].tolist())
        return hand, self.node.held, dict(self.node.part_states), list(self.node.joints)


@pytest.fixture
def stiffness(ros_graph, tmp_path):
    rig = StiffnessRig(ros_graph, tmp_path)
    rig.grasp()
    return rig


StiffnessRig.__repr__ = lambda self: "StiffnessRig()"


hostile_specs = st.builds(
    JointSpec, name=names,
    type=st.one_of(st.sampled_from(["fixed", "revolute", "prismatic", "cylindrical", "spherical", "planar",
                                    "cylinder_plane", "sphere_plane", "free", "other", ""]), st.text(max_size=8)),
    parent=st.sampled_from(["world", "block", "peg", "ghost", ""]), child=st.sampled_from(["peg", "block", "ghost", ""]),
    axis_point=points, axis_direction=vectors, plane_point=points, plane_normal=vectors, center=points,
    translation_lower_m=hostile_floats, translation_upper_m=hostile_floats,
    rotation_lower_rad=hostile_floats, rotation_upper_rad=hostile_floats)


@node_fuzz_settings()
@given(kind=st.sampled_from(["hand", "hand", "parts", "joints", "grasp"]), pose=poses, frame_id=frames,
       stamp_offset_s=st.sampled_from([-1e9, -1.0, -0.001, 0.0, 0.0005, 1e6]), states=hostile_part_arrays,
       specs=st.lists(hostile_specs, max_size=3), flexion=hostile_floats)
def test_stiffness_controller_rejects_bad_input_and_still_answers_every_hand_pose(
        stiffness, kind, pose, frame_id, stamp_offset_s, states, specs, flexion) -> None:
    rig = stiffness
    COUNTS["node: stiffness controller (hand, parts, joints, grasp)"] += 1
    hand, held, samples, joints = rig.state()
    stamp = _stamp(max(rig.t_s + stamp_offset_s, 0.0))
    if kind == "hand":
        message = PoseStamped(pose=pose)
        message.header.stamp, message.header.frame_id = stamp, frame_id
        out = rig.send_hand(message)  # exactly one wrench per hand pose, also for a bad one
        if wire(frame_id) not in ("", "world") or pose_is_valid(pose, QUATERNION_NORM_TOLERANCE) is False:
            COUNTS["node: stiffness controller, of which must be rejected"] += 1
            assert [out.wrench.force.x, out.wrench.force.y, out.wrench.force.z, out.wrench.torque.x, out.wrench.torque.y,
                    out.wrench.torque.z] == pytest.approx([0.0] * 6, abs=1e-12)  # no force from it
            assert rig.state()[:2] == (hand, held)
    elif kind == "parts":
        states.header.stamp = stamp
        deliver_part_states(rig.graph, rig.node, rig.parts_pub, states)
        for state in states.parts:
            bad = (wire(state.name) not in rig.node.parts
                   or pose_is_valid(state.pose, QUATERNION_NORM_TOLERANCE) is False) or not finite(
                state.com, state.twist.linear, state.twist.angular)
            name = wire(state.name)
            if bad and name in samples and all(wire(s.name) != name or s is state for s in states.parts):
                assert rig.node.part_states[name] is samples[name]  # the previous state is kept
        assert set(rig.node.part_states) <= set(rig.node.parts)
    elif kind == "joints":
        deliver(rig.graph, rig.handled, rig.joints_pub, JointSpecArray(joints=specs))
        assert all(j.parent in ("world", *rig.node.parts) and j.child in ("world", *rig.node.parts)
                   for j in rig.node.joints)
    else:  # the glove stays closed: a repeated grasp with odd numbers changes nothing
        deliver(rig.graph, rig.handled, rig.glove_pub, GraspState(grasping=True, flexion_rad=flexion,
                                                                  close_threshold_rad=flexion))
        assert rig.state()[:2] == (hand, held)
    for out in rig.wrenches:
        assert finite(out.wrench.force, out.wrench.torque), out
    # still working: a normal hand pose gives one wrench with its stamp (re-grasp if a fault released the peg)
    rig.parts()
    if kind == "joints":
        deliver(rig.graph, rig.handled, rig.joints_pub, JointSpecArray())
    if rig.node.held is None:
        rig.grasp()
    out = rig.hand((0.0, 0.0, 0.046))
    assert out.part == "peg" and finite(out.wrench.force, out.wrench.torque)


# -- physics --------------------------------------------------------------------------------

@pytest.fixture
def physics(ros_graph):
    node = ros_graph.add_node(PhysicsNode(context=ros_graph.context, parameter_overrides=[
        Parameter("scene", value=SCENE), Parameter("use_clock_lockstep", value=True)]))
    helper = ros_graph.create_node("fuzzer")
    states: list[PartStateArray] = []
    helper.create_subscription(PartStateArray, topics.PART_STATES, states.append, topics.STREAM_QOS)
    clock = helper.create_publisher(Clock, topics.CLOCK, 10)
    wrenches = helper.create_publisher(HandWrench, topics.HAND_WRENCH, topics.STREAM_QOS)
    specs = helper.create_publisher(JointSpecArray, topics.JOINT_SPECS, topics.LATCHED_QOS)
    wait_matched(ros_graph, clock, wrenches, specs, node.state_publisher)
    return Bench(graph=ros_graph, node=node, handled=Handled(node), clock=clock, wrenches=wrenches, specs=specs,
                 states=states)


def physics_state(node) -> tuple:
    return (sorted(node.engine.joints), {k: (v[0].tolist(), v[1].tolist()) for k, v in node.wrenches.items()})


@node_fuzz_settings()
@given(kind=st.sampled_from(["wrench", "wrench", "joints", "clock"]), wrench=hostile_wrenches, part=names,
       specs=st.lists(hostile_specs, max_size=3), clock_step_s=st.sampled_from([-1e3, -0.01, 0.0, 1e-4, 0.002, 0.05, 1e5]),
       nanosec=st.sampled_from([None, 999_999_999, 1_000_000_000]))
def test_physics_rejects_bad_input_and_keeps_stepping(physics, kind, wrench, part, specs, clock_step_s, nanosec) -> None:
    graph, node, handled, clock, wrenches, specs_pub, states = (
        physics.graph, physics.node, physics.handled, physics.clock, physics.wrenches, physics.specs, physics.states)
    COUNTS["node: physics (wrench, joint specs, clock)"] += 1
    before = physics_state(node)
    if kind == "wrench":
        wrench.part = part
        deliver(graph, handled, wrenches, wrench)
        if wire(part) and (wire(part) not in node.engine.part_names or not (finite(wrench.wrench.force)
                                                                and finite(wrench.wrench.torque))):
            COUNTS["node: physics, of which must be rejected"] += 1
            assert physics_state(node) == before  # rejected: the held wrenches stay as they were
    elif kind == "joints":
        deliver(graph, handled, specs_pub, JointSpecArray(joints=specs))
        assert set(node.engine.joints) <= {s.name for s in specs} | set(before[0])
    else:
        stamp = _stamp(max(node.engine.time + clock_step_s, 0.0))
        if nanosec is not None:
            stamp.nanosec = nanosec
        deliver(graph, handled, clock, Clock(clock=stamp))
    # still working: a clock tick steps the engine and publishes finite part states
    # (a step rolled back after a hostile force does not advance the time, so the stamp is the engine's)
    count, start_s = len(states), node.engine.time
    for _ in range(3):  # the first /clock only fixes the time origin; then one publish period
        origin_s = getattr(node, "time_origin_s", 0.0)
        period_steps = getattr(node, "steps_per_publish", 2)
        target_s = origin_s + (node.steps_done + period_steps + 0.5) * node.engine.timestep
        deliver(graph, handled, clock, Clock(clock=_stamp(target_s)))
        if node.engine.time > start_s:
            break
    assert node.engine.time > start_s, "a clock tick did not advance the simulation"
    published = _stamp(getattr(node, "time_origin_s", 0.0) + node.engine.time)

    def answer():
        return new_since(states, count, lambda m: m.header.stamp == published)
    assert graph.spin_until(answer, 5.0)
    assert [p.name for p in answer()[0].parts] == ["block", "peg"]
    for state in answer()[0].parts:
        assert finite(state.pose.position, state.com, state.twist.linear, state.twist.angular), state
        assert pose_is_valid(state.pose, QUATERNION_NORM_TOLERANCE) is not False, state
