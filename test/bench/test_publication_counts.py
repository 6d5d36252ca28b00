"""bench/publication_counts.py: exact counts of a node run through run_node, also after SIGINT mid-stream."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from rclpy.publisher import Publisher
from std_msgs.msg import Int64

from virdas_ros.ros.topics import STREAM_QOS

BENCH = Path(__file__).resolve().parents[2] / "bench"
PUBLICATION_COUNTS_ENV = "VIRDAS_PUBLICATION_COUNTS_DIR"

# A tiny node run through run_node: publishes 1, 2, 3, ... on /ticker/count at rate_hz (up to
# TICKER_LIMIT messages, 0 for no limit) once someone listens, and has a second publisher that
# never publishes.
TICKER = textwrap.dedent("""
    import os, sys
    from rclpy.node import Node
    from std_msgs.msg import Int64
    from virdas_ros.ros.node_main import run_node
    from virdas_ros.ros.topics import STREAM_QOS

    LIMIT = int(os.environ.get("TICKER_LIMIT", "0"))

    class Ticker(Node):
        def __init__(self):
            super().__init__("ticker")
            rate_hz = self.declare_parameter("rate_hz", 100.0).value
            self.publisher = self.create_publisher(Int64, "/ticker/count", STREAM_QOS)
            self.create_publisher(Int64, "/ticker/silent", 10)
            self.sent = 0
            self.create_timer(1.0 / rate_hz, self.tick)

        def tick(self):
            if (LIMIT and self.sent >= LIMIT) or self.publisher.get_subscription_count() == 0:
                return  # the listener hears every message
            self.sent += 1
            self.publisher.publish(Int64(data=self.sent))

    sys.exit(run_node(Ticker))
""")


def start_ticker(ros_graph, tmp_path: Path, rate_hz: float, limit: int) -> tuple[subprocess.Popen, Path]:
    script = tmp_path / "ticker.py"
    script.write_text(TICKER, encoding="utf-8")
    counts = tmp_path / f"counts_{limit}_{rate_hz:g}_{len(list(tmp_path.iterdir()))}"
    env = {**ros_graph.env(), PUBLICATION_COUNTS_ENV: str(counts), "TICKER_LIMIT": str(limit)}
    process = subprocess.Popen([sys.executable, str(BENCH / "publication_counts.py"), str(script), "--ros-args", "-p",
                                f"rate_hz:={rate_hz}"], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return process, counts


def stop(process: subprocess.Popen) -> tuple[int, str]:
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    return process.returncode, output


def read_document(counts: Path) -> dict:
    files = list(counts.glob("*.json"))
    assert len(files) == 1, files
    assert files[0].name.startswith("ticker-")
    return json.loads(files[0].read_text(encoding="utf-8"))


def test_counts_every_publication_and_what_happened_while_the_node_was_built(ros_graph, tmp_path):
    received = []
    node = ros_graph.create_node("listener")
    node.create_subscription(Int64, "/ticker/count", lambda m: received.append(m.data), STREAM_QOS)
    process, counts = start_ticker(ros_graph, tmp_path, rate_hz=200.0, limit=50)
    try:
        assert ros_graph.spin_until(lambda: 50 in received, timeout_s=60.0), received[-5:]
    finally:
        code, output = stop(process)
    assert code == 0, output
    document = read_document(counts)
    assert document["node"] == "/ticker" and document["pid"] == process.pid
    assert document["topics"]["/ticker/count"] == 50
    assert document["topics"]["/ticker/silent"] == 0  # a publisher that never published is listed
    publishers = {p["topic"]: p for p in document["publishers"]}
    assert publishers["/ticker/count"]["count_when_built"] == 0  # the timer publishes once it spins
    assert publishers["/ticker/count"]["first_ns"] <= publishers["/ticker/count"]["last_ns"]
    assert publishers["/ticker/silent"]["first_ns"] is None
    # The parameter declarations (use_sim_time, rate_hz) were published while the node was built.
    assert publishers["/parameter_events"]["count_when_built"] >= 2
    assert publishers["/parameter_events"]["count"] >= publishers["/parameter_events"]["count_when_built"]
    assert {p["node_name"] for p in document["publishers"]} == {"ticker"}  # each publisher's node, by name


def test_sigint_mid_stream_leaves_no_delivered_message_uncounted(ros_graph, tmp_path):
    """At 1 kHz a SIGINT lands while the timer publishes: the count must still cover every DDS
    sequence number delivered (a KeyboardInterrupt between publish and count once missed one),
    and the node must exit 0 (not the RCLError of a wait set on a shut-down context)."""
    sequences: list[int] = []
    node = ros_graph.create_node("listener")

    def take(data, info):
        sequences.append(info["publication_sequence_number"])
    node.create_subscription(Int64, "/ticker/count", take, STREAM_QOS, raw=True)
    for _ in range(5):  # the race is hit about one time in three
        sequences.clear()
        process, counts = start_ticker(ros_graph, tmp_path, rate_hz=1000.0, limit=0)
        try:
            assert ros_graph.spin_until(lambda: len(sequences) >= 300, timeout_s=60.0)
        finally:
            code, output = stop(process)
        assert code == 0, output
        # Whatever was still on its way has arrived once nothing new comes in (bounded wait).
        before = -1
        while before != len(sequences):
            before = len(sequences)
            ros_graph.spin_until(lambda: len(sequences) > before, timeout_s=0.5)
        count = read_document(counts)["topics"]["/ticker/count"]
        assert max(sequences) <= count, (max(sequences), count)
        assert count >= 300


def test_the_counter_restores_rclpy_and_counts_per_topic_in_process(ros_graph, tmp_path, publication_counts):
    original = Publisher.publish
    with publication_counts.PublicationCounter() as counter:
        assert Publisher.publish is not original
        node = ros_graph.create_node("in_process")
        a = node.create_publisher(Int64, "a", 10)
        b = node.create_publisher(Int64, "/b", 10)
        for _ in range(3):
            a.publish(Int64(data=1))
        b.publish(Int64(data=2))
        with pytest.raises(TypeError):
            b.publish("not a message")  # a publish that raised is not counted
        counter.mark_built()
        b.publish(Int64(data=3))
    assert Publisher.publish is original
    a.publish(Int64(data=4))  # after the context: not counted
    assert counter.counts["/a"] == 3 and counter.counts["/b"] == 2
    path = counter.write(tmp_path / "counts", "/in_process")
    document = json.loads(path.read_text(encoding="utf-8"))
    assert path.name == f"in_process-{os.getpid()}.json"
    assert document["topics"]["/a"] == 3
    assert {p["topic"]: p["count_when_built"] for p in document["publishers"]}["/b"] == 1
    assert not list((tmp_path / "counts").glob(".*partial"))
