"""The graph across two "hosts" (network namespaces joined by a veth pair): messages cross, stop when the link is cut, resume.

Needs root and iproute2 (skipped with the reason otherwise). Processes run with
``ip netns exec``, on a reserved ROS domain, ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET with the graph's
profile for several hosts, and UDP only (Fast DDS would otherwise take shared memory, which crosses
namespaces on one machine); one test runs the graph's one-host profile beside them.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from virdas_ros.ros.dds_profile import LOOPBACK_DDS_PROFILE, PROFILE_VARIABLES, use_graph_dds_profile
from virdas_ros.testing.netns import Processes, unavailable_reason, wait_for

REASON = unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "scenes" / "peg_in_hole.yaml"
BIN = Path(sys.executable).parent

TALKER = """
import sys, rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException
rclpy.init()
node = rclpy.create_node("talker")
publisher = node.create_publisher(PoseStamped, "/hand/pose", 10)
count = [0]
def tick():
    message = PoseStamped()
    message.header.stamp = node.get_clock().now().to_msg()
    message.header.frame_id = "world"
    message.pose.position.x = float(count[0])
    message.pose.orientation.w = 1.0
    publisher.publish(message)
    count[0] += 1
node.create_timer(0.02, tick)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""

LISTENER = """
import sys, rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException
rclpy.init()
node = rclpy.create_node("listener")
node.create_subscription(PoseStamped, "/hand/pose", lambda m: print(int(m.pose.position.x), flush=True), 10)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
"""




def collect_lines(stream, into: list) -> threading.Thread:
    def read() -> None:
        for line in stream:
            into.append((time.monotonic(), line.strip()))
    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread


def test_messages_cross_stop_when_the_link_is_cut_and_resume(hosts) -> None:
    pair, processes = hosts
    received: list[tuple[float, str]] = []
    listener = processes.start(pair.command(pair.b, [sys.executable, "-c", LISTENER]), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
    collect_lines(listener.stdout, received)
    started_s = time.monotonic()
    processes.start(pair.command(pair.a, [sys.executable, "-c", TALKER]), stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE)
    assert wait_for(lambda: len(received) >= 10, 20.0), f"no messages crossed from A to B: {received[:3]}"
    print(f"\nfirst message crossed {received[0][0] - started_s:.2f} s after the talker's start", end="")

    pair.set_link(False)
    assert not pair.link_is_up()
    cut_at = time.monotonic()
    wait_for(lambda: False, 0.3)  # what was in flight arrives or is dropped
    count_after_cut = len(received)
    wait_for(lambda: False, 1.5)  # nothing may arrive while the link is down
    assert len(received) == count_after_cut, f"{len(received) - count_after_cut} messages crossed a cut link"
    assert all(t <= cut_at + 0.3 for t, _ in received)
    last_before = int(received[-1][1])

    pair.set_link(True)
    assert wait_for(lambda: any(int(line) > last_before + 5 for _, line in received[count_after_cut:]), 20.0), \
        "messages did not resume after the link came back"
    seqs = [int(line) for _, line in received]
    assert seqs == sorted(seqs)  # in order, no duplicates
    assert len(set(seqs)) == len(seqs)


def test_the_one_host_profile_keeps_the_graph_off_the_network(hosts) -> None:
    """A talker with the graph's one-host profile (the default) in A: a listener beside it hears it, a
    SUBNET listener on B never does, while B's SUBNET discovery reaches A over the veth (the test above)."""
    pair, processes = hosts
    one_host = {k: v for k, v in processes.environment.items()
                if k not in PROFILE_VARIABLES and k != "FASTDDS_BUILTIN_TRANSPORTS"}
    one_host.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    assert use_graph_dds_profile(one_host) == LOOPBACK_DDS_PROFILE
    private = Processes(one_host)
    heard_on_a: list[tuple[float, str]] = []
    heard_on_b: list[tuple[float, str]] = []
    try:
        listener_b = processes.start(pair.command(pair.b, [sys.executable, "-c", LISTENER]), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE)
        collect_lines(listener_b.stdout, heard_on_b)
        listener_a = private.start(pair.command(pair.a, [sys.executable, "-c", LISTENER]), stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE)
        collect_lines(listener_a.stdout, heard_on_a)
        started_s = time.monotonic()
        private.start(pair.command(pair.a, [sys.executable, "-c", TALKER]), stdout=subprocess.DEVNULL,
                      stderr=subprocess.PIPE)
        assert wait_for(lambda: len(heard_on_a) >= 10, 20.0), "the talker was not heard on its own host"
        print(f"\nheard on its own host {heard_on_a[0][0] - started_s:.2f} s after the talker's start", end="")
        # SUBNET discovery crossed the veth within 2 s in the test above (participants announce every 1 s);
        # 3 s more after the talker is heard at home is three announcements of B's listener.
        wait_for(lambda: False, 3.0)
        assert heard_on_b == [], f"{len(heard_on_b)} messages of a one-host graph reached the other host"
    finally:
        private.stop_all()


GRAPH_TOPICS = ["/hand/pose", "/glove/grasp", "/parts/states", "/hand/wrench", "/assembly/joint_specs"]


def test_the_graph_split_over_two_hosts_records_part_states_from_the_other_side(hosts, tmp_path) -> None:
    from virdas_ros.bag.reader import BagReader

    pair, processes = hosts
    output = tmp_path / "split.mcap"
    in_a = [
        [str(BIN / "virdas_tracker_driver"), "--ros-args", "-p", "rate_hz:=50.0"],
        [str(BIN / "virdas_glove_driver"), "--ros-args", "-p", "rate_hz:=50.0"],
        [str(BIN / "virdas_session_recorder"), "--ros-args", "-p", f"output:={output}",
         "-p", f"topics:=[{', '.join(repr(t) for t in GRAPH_TOPICS)}]", "-p", "flush_period_s:=0.2"],
    ]
    in_b = [
        [str(BIN / "virdas_constraint_manager"), "--ros-args", "-p", f"scene:={SCENE}"],
        [str(BIN / "virdas_stiffness_controller"), "--ros-args", "-p", f"scene:={SCENE}",
         "-p", f"experience_table:={tmp_path / 'table.json'}"],
        [str(BIN / "virdas_physics"), "--ros-args", "-p", f"scene:={SCENE}", "-p", "rate_hz:=500.0",
         "-p", "publish_rate_hz:=50.0"],
    ]
    started = {}
    for namespace, commands in ((pair.b, in_b), (pair.a, in_a)):
        for command in commands:
            started[Path(command[0]).name] = processes.start(
                pair.command(namespace, command), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    recorder = started["virdas_session_recorder"]

    def counts() -> dict[str, int]:
        if not output.exists():
            return {}
        try:
            return {topic: record.message_count for topic, record in BagReader(output).scan().topics.items()}
        except Exception:  # noqa: BLE001 - the recorder may be writing the header right now
            return {}

    assert wait_for(lambda: counts().get("/parts/states", 0) >= 20 and counts().get("/hand/wrench", 0) >= 20, 25.0,
                    poll_s=0.25), f"recorded so far: {counts()}"
    for name, process in started.items():
        assert process.poll() is None, f"{name} exited: {process.stderr.read() if process.stderr else ''}"
    assert processes.stop(recorder) == 0
    reader = BagReader(output)
    scan = reader.scan()
    assert scan.complete and not scan.problems
    recorded = {topic: record.message_count for topic, record in scan.topics.items()}
    # Part states and wrenches exist only in B (physics, stiffness controller), hand poses only in A:
    # the recorder in A holds both, so the graph worked across the link both ways.
    assert recorded["/parts/states"] >= 20 and recorded["/hand/wrench"] >= 20 and recorded["/hand/pose"] >= 20
    from rclpy.serialization import deserialize_message
    from virdas_msgs.msg import PartStateArray

    states = [deserialize_message(m.data, PartStateArray) for m in reader.messages(["/parts/states"])]
    assert {p.name for p in states[-1].parts} == {"block", "peg"}
