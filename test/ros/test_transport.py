"""The graph's transport on one host: a process of the graph maps no shared memory, and what a killed one leaves is removed.

A tracker driver relays poses from the test to the test (it subscribes and publishes), in its
own process started as the session's processes are (``ProcessGraph``, the test harness's
environment). Its ``/proc/<pid>/maps`` and open files are read while it is passing messages.
The same process started with rmw_fastrtps's LOCALHOST transports (the ``shm`` transport) is
the control: there the check finds the Fast DDS segments, and the ones its SIGKILL left behind
are removed by the harness's clean-up.
"""

from __future__ import annotations

import mmap
import os
import secrets
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped

from virdas_ros.session.launch import ProcessGraph
from virdas_ros.ros.dds_profile import LOOPBACK_DDS_PROFILE, transport_environment
from virdas_ros.ros.topics import HAND_POSE, STREAM_QOS
from virdas_ros.testing.leftovers import (
    SHM_DIRECTORY, fastdds_shm_files, fastdds_shm_mappings, kill_children, remove_dead_fastdds_shm,
    shm_files_in_use,
)

INPUT_TOPIC = "/transport_check/pose"
# A node process's start and discovery: measured 2.1 s from the start to the first relayed pose, at a load average
# of 14 on the 2-core machine (printed with -s); 30 s.
START_DEADLINE_S = 30.0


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
        # A SIGKILL runs no clean-up: the segments stay, unless another process's Fast DDS (any ROS 2
        # process on the machine that starts a shared-memory participant) has removed them as zombies.
        left = own_segments & fastdds_shm_files()
    finally:
        graph.stop()
    # A dead segment can still be open in some other process when the clean-up first looks (on a
    # machine shared with other jobs): the clean-up is repeated for up to 10 s.
    removed: set[str] = set()
    deadline_s = time.monotonic() + 10.0
    while not left <= removed and time.monotonic() < deadline_s:
        removed |= set(remove_dead_fastdds_shm(baseline, fresh_s=0.0))
        time.sleep(0.2)
    assert left <= removed, (left - removed, shm_files_in_use() & left)
    assert not own_segments & fastdds_shm_files()
    assert not removed & baseline  # what was there before is not the run's to remove


def test_the_clean_up_removes_dead_segments_and_keeps_used_ones_and_older_ones(tmp_path):
    token = secrets.token_hex(6)
    dead, used, fresh = (SHM_DIRECTORY / f"fastrtps_virdastest_{token}_{what}" for what in ("dead", "used", "fresh"))
    before = SHM_DIRECTORY / f"fastrtps_virdastest_{token}_before"
    unrelated = SHM_DIRECTORY / f"virdastest_{token}_unrelated"
    for path in (before, dead, used, fresh, unrelated):
        path.write_bytes(b"\0" * 4096)
    try:
        baseline = fastdds_shm_files()
        assert before.name in baseline and unrelated.name not in baseline  # only Fast DDS's names count
        baseline.discard(dead.name)
        baseline.discard(used.name)
        baseline.discard(fresh.name)
        old_s = time.time() - 60.0
        for path in (dead, used):
            os.utime(path, (old_s, old_s))  # made a minute ago, by a process since killed
        with open(used, "r+b") as handle, mmap.mmap(handle.fileno(), 4096):  # a live process maps it
            removed = remove_dead_fastdds_shm(baseline, fresh_s=10.0)
            assert removed == [dead.name]
        assert not dead.exists() and used.exists() and fresh.exists() and before.exists()
    finally:
        for path in (before, dead, used, fresh, unrelated):
            path.unlink(missing_ok=True)


def test_a_child_process_left_running_is_ended():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    found = kill_children(timeout_s=5.0)
    assert any(line.startswith(f"{child.pid} ") for line in found), found
    assert child.wait(timeout=5.0) is not None  # ended, and reaped here
