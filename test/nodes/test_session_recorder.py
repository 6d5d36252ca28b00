"""The session recorder: in-process round trips, discovery of new topics, SIGTERM/SIGKILL, and 1 kHz load."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import JointState

from virdas_msgs.msg import GraspState
from virdas_ros.bag.reader import BagReader
from virdas_ros.bag.recover import recover
from virdas_ros.core.errors import InputError
from virdas_ros.nodes.session_recorder import SessionRecorder
from virdas_ros.ros.topics import LATCHED_QOS, STREAM_QOS


def make_recorder(ros_graph, output: Path, **parameters) -> SessionRecorder:
    overrides = [Parameter("output", value=str(output))]
    overrides += [Parameter(name, value=value) for name, value in parameters.items()]
    return ros_graph.add_node(SessionRecorder(context=ros_graph.context, parameter_overrides=overrides))


def pose(i: int) -> PoseStamped:
    message = PoseStamped()
    message.header.frame_id = "world"
    message.pose.position.x = float(i)
    return message


def test_recorded_messages_read_back_equal_with_custom_types_and_qos(ros_graph, tmp_path) -> None:
    output = tmp_path / "rec.mcap"
    source = ros_graph.create_node("source")
    pose_pub = source.create_publisher(PoseStamped, "/hand/pose", STREAM_QOS)
    grasp_pub = source.create_publisher(GraspState, "/glove/grasp", LATCHED_QOS)
    recorder = make_recorder(ros_graph, output, topics=["/hand/pose", "glove/grasp"])
    assert ros_graph.spin_until(lambda: pose_pub.get_subscription_count() and grasp_pub.get_subscription_count())
    poses = [pose(i) for i in range(50)]
    grasps = [GraspState(grasping=i % 2 == 0, flexion_rad=0.1 * i) for i in range(10)]
    for message in poses:
        pose_pub.publish(message)
    for message in grasps:
        grasp_pub.publish(message)
    assert ros_graph.spin_until(lambda: recorder.writer.message_count == 60)
    recorder.close()
    reader = BagReader(output)
    messages = list(reader.messages())
    assert reader.complete
    assert [deserialize_message(m.data, PoseStamped) for m in messages if m.topic == "/hand/pose"] == poses
    assert [deserialize_message(m.data, GraspState) for m in messages if m.topic == "/glove/grasp"] == grasps
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(output) as bag:  # rosbags checks every chunk's CRC
        qos = {c.topic: c.ext.offered_qos_profiles for c in bag.connections}
        assert qos["/glove/grasp"][0].durability.name == "TRANSIENT_LOCAL"
        assert qos["/hand/pose"][0].reliability.name == "RELIABLE"
        for connection in bag.connections:
            if connection.msgtype not in store.types:
                store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        decoded = [(c.topic, store.deserialize_cdr(raw, c.msgtype)) for c, _, raw in bag.messages()]
    assert [m.pose.position.x for t, m in decoded if t == "/hand/pose"] == [p.pose.position.x for p in poses]
    assert [(m.grasping, m.flexion_rad) for t, m in decoded if t == "/glove/grasp"] == [
        (g.grasping, g.flexion_rad) for g in grasps]
    with output.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        by_mcap = [(d.channel.topic, d.decoded_message) for d in reader.iter_decoded_messages(log_time_order=False)]
    assert [m.pose.position.x for t, m in by_mcap if t == "/hand/pose"] == [p.pose.position.x for p in poses]
    assert [m.flexion_rad for t, m in by_mcap if t == "/glove/grasp"] == [g.flexion_rad for g in grasps]


def test_all_discovers_topics_that_appear_later_and_honours_exclude(ros_graph, tmp_path) -> None:
    output = tmp_path / "all.mcap"
    recorder = make_recorder(ros_graph, output, all=True, exclude="^/(rosout|parameter_events)$",
                             discovery_period_s=0.05)
    ros_graph.spin_for(0.2)
    late = ros_graph.create_node("late_publisher")
    joint_pub = late.create_publisher(JointState, "/glove/joint_states", STREAM_QOS)
    assert ros_graph.spin_until(lambda: joint_pub.get_subscription_count() > 0)
    joint_pub.publish(JointState(name=["index"], position=[0.5]))
    assert ros_graph.spin_until(lambda: recorder.writer.message_count == 1)
    assert recorder.recorded_topics == ["/glove/joint_states"]


def test_nothing_to_record_is_a_clear_error(ros_graph, tmp_path) -> None:
    with pytest.raises(InputError, match="nothing to record"):
        SessionRecorder(context=ros_graph.context, parameter_overrides=[
            Parameter("output", value=str(tmp_path / "x.mcap"))])


# ---------------------------------------------------------------------------- as a process

def start_recorder(ros_graph, output: Path, *topics: str, flush_period_s: float = 0.1) -> subprocess.Popen:
    command = [sys.executable, "-m", "virdas_ros.cli.main", "bag", "record", "-o", str(output),
               "--flush-period", str(flush_period_s), *topics]
    return subprocess.Popen(command, env=ros_graph.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def readable_count(path: Path) -> int:
    if not path.exists() or path.stat().st_size < 8:
        return 0
    try:
        return sum(1 for _ in BagReader(path).messages())
    except Exception:  # noqa: BLE001 - the file may be mid-write
        return 0


class RatePublisher:
    """Publishes on several topics at ``rate_hz`` each from a thread, counting what it sent."""

    def __init__(self, publishers, rate_hz: float, count: int) -> None:
        self.publishers, self.period_s, self.count = publishers, 1.0 / rate_hz, count
        self.sent = {topic: 0 for topic in publishers}
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        start = time.perf_counter()
        for i in range(self.count):
            due = start + i * self.period_s
            while (delay := due - time.perf_counter()) > 0:
                time.sleep(min(delay, 0.0005))
            for topic, publisher in self.publishers.items():
                publisher.publish(pose(i))
                self.sent[topic] += 1


def wait_for_subscribers(ros_graph, publishers, process) -> None:
    ok = ros_graph.spin_until(lambda: all(p.get_subscription_count() > 0 for p in publishers)
                              or process.poll() is not None, 20.0)
    assert ok and process.poll() is None, process.communicate()[1] if process.poll() is not None else ""


def test_sigterm_finalizes_the_file_and_nothing_is_lost_at_1khz_on_four_topics(ros_graph, tmp_path) -> None:
    output = tmp_path / "load.mcap"
    topics = [f"/load/stream_{i}" for i in range(4)]
    process = start_recorder(ros_graph, output, *topics)
    node = ros_graph.create_node("load_source")
    publishers = {t: node.create_publisher(PoseStamped, t, STREAM_QOS) for t in topics}
    wait_for_subscribers(ros_graph, publishers.values(), process)
    load = RatePublisher(publishers, rate_hz=1000.0, count=2000)  # 2 s, 8000 messages in all
    load.thread.start()
    assert ros_graph.spin_until(lambda: not load.thread.is_alive(), 30.0)
    total_sent = sum(load.sent.values())
    assert ros_graph.spin_until(lambda: readable_count(output) == total_sent, 20.0)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=20)
    assert process.returncode == 0, stderr
    assert "Traceback" not in stderr
    reader = BagReader(output)
    scan = reader.scan()
    assert scan.complete and scan.problems == []
    assert {t: r.message_count for t, r in scan.topics.items()} == load.sent
    xs = [deserialize_message(m.data, PoseStamped).pose.position.x for m in reader.messages(["/load/stream_0"])]
    assert xs == [float(i) for i in range(2000)]  # every message, in order


def test_sigkill_leaves_a_file_readable_up_to_the_last_flush_and_recover_rewrites_it(ros_graph, tmp_path) -> None:
    output = tmp_path / "killed.mcap"
    process = start_recorder(ros_graph, output, "/hand/pose", flush_period_s=0.1)
    node = ros_graph.create_node("pose_source")
    publisher = node.create_publisher(PoseStamped, "/hand/pose", STREAM_QOS)
    wait_for_subscribers(ros_graph, [publisher], process)
    for i in range(300):
        publisher.publish(pose(i))
    assert ros_graph.spin_until(lambda: readable_count(output) == 300, 20.0)
    os.kill(process.pid, signal.SIGKILL)
    process.communicate(timeout=10)
    scan = BagReader(output).scan()
    assert not scan.complete
    assert scan.topics["/hand/pose"].message_count == 300
    assert any("without a footer" in problem for problem in scan.problems)
    recovered = tmp_path / "recovered.mcap"
    recover(output, recovered)
    after = BagReader(recovered).scan()
    assert after.complete and after.problems == [] and after.message_count == 300
    with RosbagsReader(recovered) as bag:
        assert bag.message_count == 300
        assert bag.topics["/hand/pose"].msgtype == "geometry_msgs/msg/PoseStamped"


@pytest.mark.parametrize("polled", [False, True], ids=["spun", "polled"])
def test_on_simulated_time_what_comes_before_the_clock_is_logged_at_its_first_time(ros_graph, tmp_path, polled) -> None:
    from rosgraph_msgs.msg import Clock

    from virdas_ros.session.graph import RecorderThread

    output = tmp_path / "sim.mcap"
    source = ros_graph.create_node("source")
    pose_pub = source.create_publisher(PoseStamped, "/hand/pose", STREAM_QOS)
    clock_pub = source.create_publisher(Clock, "/clock", 10)
    overrides = [Parameter("output", value=str(output)), Parameter("topics", value=["/hand/pose", "/clock"]),
                 Parameter("use_sim_time", value=True)]
    recorder = SessionRecorder(context=ros_graph.context, parameter_overrides=overrides)
    thread = RecorderThread(recorder) if polled else None
    if not polled:
        ros_graph.add_node(recorder)
    assert ros_graph.spin_until(lambda: pose_pub.get_subscription_count() and clock_pub.get_subscription_count(), 20.0)
    pose_pub.publish(pose(0))  # before any clock: held
    assert ros_graph.spin_until(lambda: recorder.received_counts.get("/hand/pose", 0) == 0 and recorder._before_clock, 10.0)
    clock = Clock()
    clock.clock.sec = 5
    clock_pub.publish(clock)
    assert ros_graph.spin_until(lambda: recorder.get_clock().now().nanoseconds > 0 or polled, 10.0)
    pose_pub.publish(pose(1))
    assert ros_graph.spin_until(lambda: recorder.received_counts.get("/hand/pose", 0) == 2, 10.0)
    if thread is not None:
        thread.stop()
        recorder.destroy_node()  # closes the file; not in the harness's executor
    else:
        recorder.close()
    log_times = [m.log_time_ns for m in BagReader(output).messages(topics=["/hand/pose"])]
    assert log_times == [5_000_000_000, 5_000_000_000]
