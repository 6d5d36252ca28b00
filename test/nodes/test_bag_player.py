"""The bag player in-process: content and timing, rate, offset, filter, remap, loop, /clock, pause services."""

import statistics
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from virdas_msgs.msg import GraspState
from virdas_ros.bag.importer import write_session
from virdas_ros.bag.reader import BagReader
from virdas_ros.core.grasp import SyntheticGlove
from virdas_ros.core.trajectory import ApproachInsertMotion, sample_motion
from virdas_ros.nodes.bag_player import BagPlayer
from virdas_ros.nodes.session_recorder import SessionRecorder
from virdas_ros.ros.topics import STREAM_QOS

START_S = 1_735_689_600.0
# Play-then-record timing tolerance, relative to the first message: every message within
# TIMING_MAX_ERROR_S, and the median within TIMING_MEDIAN_ERROR_S (2-core CI, Python player).
TIMING_MAX_ERROR_S = 0.050
TIMING_MEDIAN_ERROR_S = 0.005


@pytest.fixture
def session_bag(tmp_path) -> Path:
    """A 1.2 s peg-in-hole session at 50 Hz: hand pose, glove joints and grasp (183 messages)."""
    motion = ApproachInsertMotion(move_start_s=0.2, move_duration_s=0.8, total_duration_s=1.2)
    trajectory = sample_motion(motion, 50.0)
    glove = SyntheticGlove(grasp_time_s=0.1, release_time_s=1.1, total_duration_s=1.2, transition_s=0.05)
    positions = np.array([glove.positions_at(float(t)) for t in trajectory.times_s])
    path = tmp_path / "session.mcap"
    write_session(path, trajectory, (trajectory.times_s, glove.joint_names, positions), time_offset_s=START_S)
    return path


def make_player(ros_graph, bag: Path, **parameters) -> BagPlayer:
    overrides = [Parameter("bag", value=str(bag))] + [Parameter(k, value=v) for k, v in parameters.items()]
    return ros_graph.add_node(BagPlayer(context=ros_graph.context, parameter_overrides=overrides))


def call(ros_graph, service_type, name, request):
    client = ros_graph.create_node(f"client_{name.strip('/').replace('/', '_')}").create_client(service_type, name)
    assert ros_graph.spin_until(lambda: client.service_is_ready(), 10.0)
    future = client.call_async(request)
    assert ros_graph.spin_until(future.done, 10.0)
    return future.result()


def test_play_then_record_again_gives_equal_content_and_timing(ros_graph, session_bag, tmp_path) -> None:
    output = tmp_path / "again.mcap"
    recorder = ros_graph.add_node(SessionRecorder(context=ros_graph.context, parameter_overrides=[
        Parameter("output", value=str(output)),
        Parameter("topics", value=["/hand/pose", "/glove/joint_states", "/glove/grasp"])]))
    player = make_player(ros_graph, session_bag, start_paused=True)
    assert ros_graph.spin_until(lambda: len(recorder.recorded_topics) == 3, 10.0)
    assert ros_graph.spin_until(lambda: all(p.get_subscription_count() for p in player._topic_publishers.values()))
    assert call(ros_graph, Trigger, "/bag_player/resume", Trigger.Request()).success
    assert ros_graph.spin_until(lambda: player.finished.is_set() and recorder.writer.message_count == 183, 20.0)
    recorder.close()
    original = list(BagReader(session_bag).messages())
    again = list(BagReader(output).ordered_messages())
    key = lambda m: (m.topic, m.data)  # noqa: E731
    assert sorted(map(key, original)) == sorted(map(key, again))
    for topic in ("/hand/pose", "/glove/grasp"):
        t0 = [m.log_time_ns for m in original if m.topic == topic]
        t1 = [m.log_time_ns for m in again if m.topic == topic]
        errors_s = [abs((a - t0[0]) - (b - t1[0])) * 1e-9 for a, b in zip(t0, t1)]
        assert max(errors_s) < TIMING_MAX_ERROR_S and statistics.median(errors_s) < TIMING_MEDIAN_ERROR_S, errors_s


def test_rate_offset_filter_and_remap(ros_graph, session_bag) -> None:
    received = []
    listener = ros_graph.create_node("listener")
    listener.create_subscription(PoseStamped, "/replay/pose", received.append, STREAM_QOS)
    grasps = []
    listener.create_subscription(GraspState, "/glove/grasp", grasps.append, STREAM_QOS)
    player = make_player(ros_graph, session_bag, rate=4.0, start_offset_s=0.6, topics=["/hand/pose"],
                         remap=["/hand/pose:=/replay/pose"], start_paused=True)
    assert ros_graph.spin_until(lambda: player._topic_publishers["/hand/pose"].get_subscription_count() > 0)
    assert call(ros_graph, SetBool, "/bag_player/set_paused", SetBool.Request(data=False)).success
    assert ros_graph.spin_until(player.finished.is_set, 10.0)
    assert ros_graph.spin_until(lambda: len(received) == 31, 5.0)  # samples at 0.60 .. 1.20 s
    first_stamp_s = received[0].header.stamp.sec + received[0].header.stamp.nanosec * 1e-9
    assert first_stamp_s == pytest.approx(START_S + 0.6, abs=1e-6)
    assert grasps == [] and list(player._topic_publishers) == ["/hand/pose"]


def test_pause_holds_messages_and_toggle_resumes(ros_graph, session_bag) -> None:
    received = []
    ros_graph.create_node("listener").create_subscription(PoseStamped, "/hand/pose", received.append, STREAM_QOS)
    player = make_player(ros_graph, session_bag, start_paused=True, topics=["/hand/pose"])
    assert ros_graph.spin_until(lambda: player._topic_publishers["/hand/pose"].get_subscription_count() > 0)
    ros_graph.spin_for(0.3)
    assert received == [] and player.published_count == 0
    assert call(ros_graph, Trigger, "/bag_player/toggle_paused", Trigger.Request()).message == "resumed"
    assert ros_graph.spin_until(lambda: len(received) > 3, 10.0)
    assert call(ros_graph, Trigger, "/bag_player/pause", Trigger.Request()).success
    count_when_paused = player.published_count
    ros_graph.spin_for(0.3)
    assert player.published_count == count_when_paused < 61
    assert not call(ros_graph, Trigger, "/bag_player/pause", Trigger.Request()).success  # already paused


def test_loop_and_clock(ros_graph, session_bag) -> None:
    clock_times_ns = []
    ros_graph.create_node("clock_listener").create_subscription(
        Clock, "/clock", lambda m: clock_times_ns.append(m.clock.sec * 10**9 + m.clock.nanosec), 10)
    player = make_player(ros_graph, session_bag, rate=5.0, loop=True, clock_hz=100.0, topics=["/glove/grasp"])
    assert ros_graph.spin_until(lambda: player.loops_done >= 2 and len(clock_times_ns) > 10, 15.0)
    assert not player.finished.is_set()
    start_ns, end_ns = int(START_S * 1e9), int((START_S + 1.2) * 1e9)
    assert all(start_ns <= t <= end_ns for t in clock_times_ns)
    assert any(b < a for a, b in zip(clock_times_ns, clock_times_ns[1:]))  # the clock went back on a loop


def test_recorded_grasp_matches_the_synthetic_script(session_bag) -> None:
    grasps = [deserialize_message(m.data, GraspState) for m in BagReader(session_bag).messages(["/glove/grasp"])]
    states = [g.grasping for g in grasps]
    assert states[0] is False and any(states) and states[-1] is False


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_lockstep_publishes_each_clock_and_message_only_after_the_graph_acknowledged_it(ros_graph, session_bag):
    from virdas_msgs.msg import LockstepAck
    from virdas_ros.ros.topics import LOCKSTEP_ACK, LOCKSTEP_QOS

    graph_node = ros_graph.create_node("stand_in")  # acknowledges as the physics and the controller would
    acks = graph_node.create_publisher(LockstepAck, LOCKSTEP_ACK, LOCKSTEP_QOS)
    heard: list[tuple[str, int]] = []
    graph_node.create_subscription(Clock, "/clock", lambda m: heard.append(("/clock", _ns(m.clock))), 10)
    graph_node.create_subscription(PoseStamped, "/hand/pose", lambda m: heard.append(("/hand/pose", _ns(m.header.stamp))),
                                   STREAM_QOS)
    for topic in ("/clock", "/hand/pose"):
        acks.publish(LockstepAck(node="stand_in", topic=topic))  # stamp 0: announced
    step_ns = 20_000_000
    player = make_player(ros_graph, session_bag, lockstep=True, lockstep_nodes=["stand_in"], lockstep_step_s=step_ns * 1e-9)
    acknowledged = 0

    def acknowledge_all() -> None:
        nonlocal acknowledged
        for topic, stamp_ns in heard[acknowledged:]:
            stamp = Clock().clock
            stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            acks.publish(LockstepAck(node="stand_in", topic=topic, stamp=stamp))
        acknowledged = len(heard)

    # The first clock comes, and nothing more until it is acknowledged.
    assert ros_graph.spin_until(lambda: heard, 20.0)
    ros_graph.spin_for(0.5)
    assert heard == [("/clock", player.bag_start_ns)]
    # Acknowledged as they come, the whole recording plays, then the player finishes.
    assert ros_graph.spin_until(lambda: (acknowledge_all(), player.finished.is_set())[1], 60.0)
    clocks = [stamp for topic, stamp in heard if topic == "/clock"]
    assert clocks == [player.bag_start_ns + k * step_ns for k in range(len(clocks))]
    expected_poses = BagReader(session_bag).scan().topics["/hand/pose"].message_count
    latest_clock_ns = 0
    poses = 0
    for topic, stamp_ns in heard:
        if topic == "/clock":
            latest_clock_ns = stamp_ns
        else:  # a pose comes once the clock has reached its time, within one step of it
            poses += 1
            assert latest_clock_ns - step_ns < stamp_ns <= latest_clock_ns
    assert poses == expected_poses


def test_lockstep_sends_a_message_again_to_a_node_that_announces_itself_while_it_is_awaited(ros_graph, session_bag):
    from virdas_msgs.msg import LockstepAck
    from virdas_ros.ros.topics import LOCKSTEP_ACK, LOCKSTEP_QOS

    graph_node = ros_graph.create_node("stand_in")
    acks = graph_node.create_publisher(LockstepAck, LOCKSTEP_ACK, LOCKSTEP_QOS)
    clocks: list[int] = []
    graph_node.create_subscription(Clock, "/clock", lambda m: clocks.append(_ns(m.clock)), 10)
    acks.publish(LockstepAck(node="stand_in", topic="/clock"))
    make_player(ros_graph, session_bag, lockstep=True, lockstep_nodes=["stand_in"])
    assert ros_graph.spin_until(lambda: clocks, 20.0)
    first = Clock().clock
    first.sec, first.nanosec = divmod(clocks[0], 1_000_000_000)
    acks.publish(LockstepAck(node="stand_in", topic="/clock", stamp=first))
    assert ros_graph.spin_until(lambda: len(clocks) >= 2, 20.0)
    acks.publish(LockstepAck(node="stand_in", topic="/clock"))  # "restarted": announced again, has seen nothing
    assert ros_graph.spin_until(lambda: len(clocks) >= 3, 20.0)
    assert clocks[1] == clocks[2] > clocks[0]  # the awaited clock, sent again
