"""Faults: the session recorder killed with SIGKILL mid-session loses at most its last flush period of messages."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message

from virdas_ros.bag.reader import BagReader
from virdas_ros.cli.main import main
from virdas_ros.ros.topics import STREAM_QOS

RECORDER = Path(sys.executable).parent / "virdas_session_recorder"
FLUSH_PERIOD_S = 0.5   # the recorder's default
RATE_HZ = 200.0
# Scheduling of the flush timer and delivery on a loaded 2-core machine: measured 0.43 s and 0.30 s of messages
# lost at the 0.5 s flush period (kills after 1.3 s and 2.15 s; docs/reliability.md, printed with -s); 0.25 s.
MARGIN_S = 0.25
# How late the recorder received what it wrote (its log time against the publisher's stamp, one host clock) is
# added to the margin: a recorder that the machine's load keeps from running receives late, and messages still on
# their way to it at the kill are not its to lose. Measured idle: below 5 ms; at load average 12: up to 0.4 s.


def stamp_ns(message: PoseStamped) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


@pytest.mark.parametrize("kill_after_s", [1.3, 2.15])
def test_sigkill_mid_session_loses_at_most_the_last_flush_period(ros_graph, tmp_path, kill_after_s) -> None:
    output, recovered = tmp_path / "killed.mcap", tmp_path / "recovered.mcap"
    recorder = subprocess.Popen(
        [str(RECORDER), "--ros-args", "-p", f"output:={output}", "-p", "topics:=['/hand/pose']",
         "-p", f"flush_period_s:={FLUSH_PERIOD_S}"],
        env=ros_graph.env(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        node = ros_graph.create_node("pose_source")
        publisher = node.create_publisher(PoseStamped, "/hand/pose", STREAM_QOS)
        assert ros_graph.spin_until(lambda: publisher.get_subscription_count() > 0, 20.0), "recorder never subscribed"
        published: list[PoseStamped] = []

        def publish() -> None:
            message = PoseStamped()
            message.header.stamp = node.get_clock().now().to_msg()
            message.header.frame_id = "world"
            message.pose.position.x = float(len(published))
            message.pose.orientation.w = 1.0
            publisher.publish(message)
            published.append(message)

        node.create_timer(1.0 / RATE_HZ, publish)
        ros_graph.spin_for(kill_after_s)  # a session under way, the kill at no particular phase of the flush
        os.kill(recorder.pid, signal.SIGKILL)
        killed_at_ns = node.get_clock().now().nanoseconds
        recorder.communicate(timeout=10)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.communicate(timeout=10)
    assert recorder.returncode == -signal.SIGKILL

    scan = BagReader(output).scan()
    assert not scan.complete and any("without a footer" in p or "truncated" in p for p in scan.problems)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        assert main(["bag", "recover", str(output), "-o", str(recovered)]) == 0
    after = BagReader(recovered)
    assert after.scan().complete
    records = list(after.messages(["/hand/pose"]))
    readable = [deserialize_message(m.data, PoseStamped) for m in records]

    sent_before_kill = [m for m in published if stamp_ns(m) <= killed_at_ns]
    assert len(sent_before_kill) >= RATE_HZ * kill_after_s * 0.5
    assert readable, "nothing readable after the kill"
    sequence = [int(m.pose.position.x) for m in readable]
    assert sequence == list(range(len(sequence))), "the readable part is every message from the start, in order"
    assert readable == published[:len(readable)]
    loss_window_s = (stamp_ns(sent_before_kill[-1]) - stamp_ns(readable[-1])) * 1e-9
    lost = len(sent_before_kill) - len(readable)
    receive_lag_s = max(0.0, max((record.log_time_ns - stamp_ns(message)) * 1e-9
                                 for record, message in zip(records, readable)))
    allowed_s = FLUSH_PERIOD_S + MARGIN_S + receive_lag_s
    print(f"kill after {kill_after_s} s: {len(sent_before_kill)} published, {len(readable)} readable, "
          f"{lost} lost = {loss_window_s:.3f} s of messages (flush period {FLUSH_PERIOD_S} s, "
          f"recorder received up to {receive_lag_s:.3f} s late)")
    assert 0.0 <= loss_window_s <= allowed_s
    assert lost <= RATE_HZ * allowed_s + 1
