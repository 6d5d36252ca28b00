"""Benchmark of recording and replay: recorder throughput, loss and CPU against offered load; replay timing error.

    .venv/bin/python bench/bag_bench.py            # writes bench/bag_report.md
    .venv/bin/python bench/bag_bench.py --quick    # shorter runs, for a smoke check

Not a test: figures depend on the machine. Each recorder run is a separate
`virdas bag record` process on a private ROS domain; its CPU time is read with psutil.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

REPORT = Path(__file__).resolve().parent / "bag_report.md"


def percentile(values, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")


# ---------------------------------------------------------------------------- writer ceiling

def bench_writer(seconds: float) -> list[dict]:
    """BagWriter alone (no ROS transport): messages/s and MB/s for two payload sizes and compressions."""
    from virdas_ros.bag.writer import BagWriter

    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for payload_bytes in (100, 10_000):
            payload = os.urandom(payload_bytes // 2) * 2  # half-compressible
            for compression in ("none", "lz4"):
                path = Path(scratch) / f"w_{payload_bytes}_{compression}.mcap"
                writer = BagWriter(path, compression=compression)
                channel = writer.add_topic("/bench", "std_msgs/msg/String")
                count, t0, c0 = 0, time.perf_counter(), time.process_time()
                while time.perf_counter() - t0 < seconds:
                    for _ in range(1000):
                        writer.write(channel, 1_000_000_000 + count, payload)
                        count += 1
                writer.close()
                wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
                rows.append({"payload_bytes": payload_bytes, "compression": compression,
                             "msgs_per_s": count / wall_s, "mb_per_s": count * payload_bytes / wall_s / 1e6,
                             "cpu_us_per_msg": cpu_s / count * 1e6, "file_mb": path.stat().st_size / 1e6})
    return rows


# ---------------------------------------------------------------------------- recorder under load

def bench_recorder(graph, rates_hz: list[float], topics: int, seconds: float, payload_bytes: int) -> list[dict]:
    """Offered load (topics x rate) against what `virdas bag record` wrote, and the recorder's CPU."""
    from std_msgs.msg import String

    from virdas_ros.bag.reader import BagReader
    from virdas_ros.ros.topics import STREAM_QOS

    rows = []
    node = graph.create_node("bench_source")
    names = [f"/bench/stream_{i}" for i in range(topics)]
    publishers = [node.create_publisher(String, name, STREAM_QOS) for name in names]
    message = String(data="x" * payload_bytes)
    for rate_hz in rates_hz:
        with tempfile.TemporaryDirectory() as scratch:
            output = Path(scratch) / "rec.mcap"
            process = subprocess.Popen(
                [sys.executable, "-m", "virdas_ros.cli.main", "bag", "record", "-o", str(output), *names],
                env=graph.env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            ok = graph.spin_until(lambda: all(p.get_subscription_count() > 0 for p in publishers), 30.0)
            if not ok:
                process.kill()
                raise RuntimeError(f"recorder did not subscribe: {process.communicate()[1]}")
            recorder = psutil.Process(process.pid)
            cpu0 = sum(recorder.cpu_times()[:2])
            count = int(rate_hz * seconds)
            sent = [0]

            def publish() -> None:
                start = time.perf_counter()
                for i in range(count):
                    due = start + i / rate_hz
                    while (delay := due - time.perf_counter()) > 0:
                        time.sleep(min(delay, 0.0005))
                    for publisher in publishers:
                        publisher.publish(message)
                        sent[0] += 1

            thread = threading.Thread(target=publish)
            t0 = time.perf_counter()
            thread.start()
            graph.spin_until(lambda: not thread.is_alive(), seconds * 10 + 30)
            publish_wall_s = time.perf_counter() - t0

            def recorded() -> int:
                try:
                    return sum(1 for _ in BagReader(output).messages())
                except Exception:  # noqa: BLE001 - mid-write
                    return 0

            graph.spin_until(lambda: recorded() >= sent[0], 10.0)  # drain (the recorder flushes every 0.5 s)
            cpu1 = sum(recorder.cpu_times()[:2])
            total_wall_s = time.perf_counter() - t0
            process.send_signal(2)
            process.communicate(timeout=30)
            scan = BagReader(output).scan()
            rows.append({
                "offered_msgs_per_s": topics * rate_hz, "achieved_offered_msgs_per_s": sent[0] / publish_wall_s,
                "sent": sent[0], "recorded": scan.message_count, "lost": sent[0] - scan.message_count,
                "recorded_mb_per_s": scan.message_count * (payload_bytes + 8) / publish_wall_s / 1e6,
                "recorder_cpu_percent": 100.0 * (cpu1 - cpu0) / total_wall_s,
                "cpu_us_per_msg": (cpu1 - cpu0) / max(scan.message_count, 1) * 1e6,
                "file_mb": output.stat().st_size / 1e6,
            })
            print(f"  recorder {rows[-1]}", file=sys.stderr)
    return rows


# ---------------------------------------------------------------------------- replay timing

def bench_replay(graph, rate_hz: float, seconds: float, playback_rates: list[float]) -> list[dict]:
    """Timing error of `virdas bag play` (its own process): DDS receive time vs recorded time.

    ``p50``..``max`` are relative to the first message; ``jitter`` removes the median
    error first (a constant start latency), leaving the jitter.
    """
    from geometry_msgs.msg import PoseStamped
    from std_srvs.srv import Trigger

    from virdas_ros.bag.importer import write_session
    from virdas_ros.core.trajectory import CircleMotion, sample_motion
    from virdas_ros.ros.topics import STREAM_QOS

    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        bag = Path(scratch) / "circle.mcap"
        trajectory = sample_motion(CircleMotion(period_s=seconds), rate_hz, duration_s=seconds)
        write_session(bag, trajectory, None, time_offset_s=1_735_689_600.0)
        bag_times_ns = [round(t * 1e9) for t in trajectory.times_s]
        pairs: list[tuple[int, int]] = []  # (recorded time from the header stamp, DDS receive time) [ns]

        def on_pose(message, info) -> None:
            stamp_ns = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            pairs.append((stamp_ns, info["received_timestamp"]))

        listener = graph.create_node(f"bench_listener_{int(rate_hz)}")
        listener.create_subscription(PoseStamped, "/hand/pose", on_pose, STREAM_QOS)
        resume = listener.create_client(Trigger, "/bag_player/resume")
        for playback_rate in playback_rates:
            pairs.clear()
            process = subprocess.Popen(
                [sys.executable, "-m", "virdas_ros.cli.main", "bag", "play", str(bag), "--rate", str(playback_rate),
                 "--start-paused"], env=graph.env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            graph.spin_until(lambda: listener.count_publishers("/hand/pose") > 0 and resume.service_is_ready(), 30.0)
            graph.spin_for(0.5)  # let the player's side of discovery match too (a late match delays sample 1)
            future = resume.call_async(Trigger.Request())
            graph.spin_until(future.done, 10.0)
            graph.spin_until(lambda: process.poll() is not None, seconds / playback_rate + 30)
            graph.spin_until(lambda: len(pairs) == len(bag_times_ns), 2.0)
            process.communicate(timeout=10)
            first_stamp_ns, first_receive_ns = pairs[0] if pairs else (0, 0)
            signed_ms = [((r - first_receive_ns) - (t - first_stamp_ns) / playback_rate) / 1e6 for t, r in pairs]
            errors_ms = [abs(e) for e in signed_ms]
            median_ms = statistics.median(signed_ms) if signed_ms else 0.0
            jitter_ms = [abs(e - median_ms) for e in signed_ms]
            received_count = len(pairs)
            rows.append({"rate_hz": rate_hz, "playback_rate": playback_rate, "messages": len(bag_times_ns),
                         "received": received_count, "p50_ms": percentile(errors_ms, 50),
                         "p95_ms": percentile(errors_ms, 95), "p99_ms": percentile(errors_ms, 99),
                         "max_ms": max(errors_ms) if errors_ms else float("nan"),
                         "jitter_p99_ms": percentile(jitter_ms, 99)})
            print(f"  replay {rows[-1]}", file=sys.stderr)
    return rows


def table(rows: list[dict], columns: list[tuple[str, str, str]]) -> list[str]:
    lines = ["| " + " | ".join(title for title, _, _ in columns) + " |",
             "|" + "|".join("---:" for _ in columns) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(format(row[key], spec) for _, key, spec in columns) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--output", type=Path, default=REPORT)
    args = parser.parse_args(argv)
    seconds = 1.0 if args.quick else 3.0
    from virdas_ros.testing.ros_harness import ros_graph

    print("writer ...", file=sys.stderr)
    writer_rows = bench_writer(0.5 if args.quick else 1.5)
    with ros_graph() as graph:
        print("recorder ...", file=sys.stderr)
        recorder_rows = bench_recorder(graph, [250.0, 1000.0, 2500.0, 5000.0], topics=4, seconds=seconds,
                                       payload_bytes=100)
        recorder_big = bench_recorder(graph, [1000.0], topics=2, seconds=seconds, payload_bytes=10_000)
        print("replay ...", file=sys.stderr)
        replay_rows = bench_replay(graph, 1000.0, seconds, [1.0, 2.0]) + bench_replay(graph, 100.0, seconds, [1.0, 4.0])

    command = "cd /work/main && .venv/bin/python bench/bag_bench.py" + (" --quick" if args.quick else "")
    lines = [
        "# Bag benchmark: recording throughput, CPU, loss; replay timing",
        "",
        f"Produced by `{command}` on {platform.node()} ({platform.processor() or platform.machine()}, "
        f"{psutil.cpu_count()} CPUs, Python {platform.python_version()}), {time.strftime('%Y-%m-%d %H:%M')}.",
        "",
        "## Writer alone (BagWriter, no ROS transport)",
        "",
        *table(writer_rows, [("payload [B]", "payload_bytes", "d"), ("compression", "compression", "s"),
                             ("msgs/s", "msgs_per_s", ".0f"), ("MB/s", "mb_per_s", ".1f"),
                             ("CPU [us/msg]", "cpu_us_per_msg", ".1f"), ("file [MB]", "file_mb", ".1f")]),
        "",
        "## Recorder process under load (`virdas bag record`, 4 topics of std_msgs/String, 100 B, reliable)",
        "",
        "Offered = topics x per-topic rate; lost = published - recorded (after the recorder drained).",
        "",
        *table(recorder_rows + recorder_big, [
            ("offered msgs/s", "offered_msgs_per_s", ".0f"), ("achieved offered", "achieved_offered_msgs_per_s", ".0f"),
            ("sent", "sent", "d"), ("recorded", "recorded", "d"), ("lost", "lost", "d"),
            ("MB/s", "recorded_mb_per_s", ".2f"), ("recorder CPU [%]", "recorder_cpu_percent", ".0f"),
            ("CPU [us/msg]", "cpu_us_per_msg", ".0f"), ("file [MB]", "file_mb", ".2f")]),
        "",
        "The last row is 2 topics of 10 kB messages at 1 kHz each. The publisher runs in the benchmark",
        "process on the same 2 cores; the recorder's queue (10000 per topic) absorbs bursts it drains later.",
        "",
        "## Replay timing error (`virdas bag play` process, PoseStamped)",
        "",
        *table(replay_rows, [("bag rate [Hz]", "rate_hz", ".0f"), ("playback rate", "playback_rate", ".1f"),
                             ("messages", "messages", "d"), ("received", "received", "d"),
                             ("p50 [ms]", "p50_ms", ".3f"), ("p95 [ms]", "p95_ms", ".3f"),
                             ("p99 [ms]", "p99_ms", ".3f"), ("max [ms]", "max_ms", ".3f"),
                             ("jitter p99 [ms]", "jitter_p99_ms", ".3f")]),
        "",
        "Errors are |(receive - first receive) - (recorded - first recorded) / rate|, with the receive time",
        "taken by DDS in the listening process; jitter removes the median error (a constant start latency).",
        "",
    ]
    args.output.write_text("\n".join(lines), encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
