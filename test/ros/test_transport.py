"""The graph's transport on one host: a process of the graph maps no shared memory, and what a killed one leaves is removed.

A tracker driver relays poses from the test to the test (it subscribes and publishes), in its
own process started as the session's processes are (``ProcessGraph``, the test harness's
environment). Its ``/proc/<pid>/maps`` and open files are read while it is passing messages.
The same process started with rmw_fastrtps's LOCALHOST transports (the ``shm`` transport) is
the control: there the check finds the Fast DDS segments, and the ones its SIGKILL left behind
are removed by the harness's clean-up.
"""

from __future__ import annotations

import os
import time

from geometry_msgs.msg import PoseStamped

from virdas_ros.launch import ProcessGraph
from virdas_ros.ros.dds_profile import LOOPBACK_DDS_PROFILE, transport_environment
from virdas_ros.ros.topics import HAND_POSE, STREAM_QOS
from virdas_ros.testing.leftovers import fastdds_shm_files, fastdds_shm_mappings, remove_dead_fastdds_shm

INPUT_TOPIC = "/transport_check/pose"
START_DEADLINE_S = 30.0  # a Python node process and its discovery on a loaded 2-core machine: about 3 s measured


def relaying_tracker(ros_graph, tmp_path, environment: dict[str, str]):
    """A relaying tracker driver in its own process, once poses sent to it come back; (graph, received)."""
    graph = ProcessGraph({"tracker_driver": {"source": "relay", "input_topic": INPUT_TOPIC}}, tmp_path / "logs",
                         env=environment)
    node = ros_graph.create_node("transport_check")
    received: list[PoseStamped] = []
    node.create_subscription(PoseStamped, HAND_POSE, received.append, STREAM_QOS)
    publisher = node.create_publisher(PoseStamped, INPUT_TOPIC, STREAM_QOS)
    pose = PoseStamped()
    pose.header.frame_id = "world"
    pose.pose.orientation.w = 1.0
    graph.start()
    started_s = time.monotonic()

    def relayed() -> bool:
        pose.header.stamp = node.get_clock().now().to_msg()
        publisher.publish(pose)
        return len(received) >= 5
    assert ros_graph.spin_until(relayed, START_DEADLINE_S), graph.node("tracker_driver").log_path.read_text()
    print(f"\nrelayed {time.monotonic() - started_s:.2f} s after the start", end="")
    return graph, received


def test_a_process_of_the_graph_maps_no_shared_memory_segment(ros_graph, tmp_path):
    environment = ros_graph.env()
    assert environment["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(LOOPBACK_DDS_PROFILE)
    graph, _ = relaying_tracker(ros_graph, tmp_path, environment)
    try:
        pid = graph.node("tracker_driver").process.pid
        assert graph.poll()["tracker_driver"] is None
        assert fastdds_shm_mappings(pid) == set()
        assert fastdds_shm_mappings(os.getpid()) == set()  # nor does the test's own participant
    finally:
        codes = graph.stop()
    assert codes == {"tracker_driver": 0}


def test_with_rmws_localhost_transports_it_maps_segments_and_a_kill_leaves_them_for_the_clean_up(ros_graph, tmp_path):
    baseline = fastdds_shm_files()
    environment = {**ros_graph.env(), **transport_environment("shm")}
    graph, _ = relaying_tracker(ros_graph, tmp_path, environment)
    try:
        pid = graph.node("tracker_driver").process.pid
        mapped = {os.path.basename(path) for path in fastdds_shm_mappings(pid)}
        # rmw_fastrtps's shared-memory transport: the participant's own segment and its port queues.
        own_segments = {name for name in mapped if name.startswith("fastrtps_") and "port" not in name}
        assert own_segments, mapped
        assert graph.kill("tracker_driver") == -9
        left = fastdds_shm_files()
        assert own_segments <= left  # a SIGKILL runs no clean-up: the segments stay
    finally:
        graph.stop()
    removed = remove_dead_fastdds_shm(baseline, fresh_s=0.0)
    assert own_segments <= set(removed)
    assert not own_segments & fastdds_shm_files()
    assert not set(removed) & baseline  # what was there before is not the run's to remove
