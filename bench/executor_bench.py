"""rclpy's SingleThreadedExecutor against the EventsExecutor: CPU and latency, measured in one sitting.

Case ``pubsub``: two nodes in one process, a timer at ``--rate`` publishing a PoseStamped stamped
with the wall clock and a subscription receiving it, spun as the composed graph and the test
harness spin (``spin_once`` with a 10 ms timeout, in a loop). CPU is the process's CPU time
(every thread, DDS included) over wall time; latency is receive time minus stamp. The executors
are measured alternately, ``--rounds`` times each, so that load on the machine hits both alike.

Run: ``.venv/bin/python bench/executor_bench.py [--duration 5] [--rate 1000] [--rounds 2]``; prints a
markdown table and writes bench/executor_bench.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402

from virdas_ros.ros.executors import EXECUTORS, make_executor  # noqa: E402
from virdas_ros.ros.topics import STREAM_QOS  # noqa: E402
from virdas_ros.testing.ros_harness import free_domain_id  # noqa: E402

BENCH = REPO / "bench"


def pubsub(kind: str, rate_hz: float, duration_s: float) -> dict:
    """One run of the timer-publisher and subscriber pair on a fresh context and domain."""
    with free_domain_id() as domain_id:
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
        executor = make_executor(context, kind)
        talker = Node("bench_talker", context=context)
        listener = Node("bench_listener", context=context)
        publisher = talker.create_publisher(PoseStamped, "/bench/pose", STREAM_QOS)
        latencies_s: list[float] = []

        def on_pose(message: PoseStamped) -> None:
            latencies_s.append(time.time() - (message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec))

        listener.create_subscription(PoseStamped, "/bench/pose", on_pose, STREAM_QOS)

        def on_timer() -> None:
            message = PoseStamped()
            now_ns = time.time_ns()
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
            publisher.publish(message)

        for node in (talker, listener):
            executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        talker.create_timer(1.0 / rate_hz, on_timer)
        warm_until = time.monotonic() + 0.5
        while time.monotonic() < warm_until:
            executor.spin_once(timeout_sec=0.01)
        latencies_s.clear()
        cpu_start, wall_start = time.process_time(), time.monotonic()
        while time.monotonic() - wall_start < duration_s:
            executor.spin_once(timeout_sec=0.01)
        cpu_s, wall_s = time.process_time() - cpu_start, time.monotonic() - wall_start
        received = len(latencies_s)
        values_ms = 1e3 * np.array(latencies_s) if latencies_s else np.array([np.nan])
        for node in (talker, listener):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return {"executor": kind, "rate_hz": rate_hz, "cpu_fraction": cpu_s / wall_s, "received_per_s": received / wall_s,
            "latency_p50_ms": float(np.percentile(values_ms, 50)), "latency_p99_ms": float(np.percentile(values_ms, 99))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="seconds of each run")
    parser.add_argument("--rate", type=float, nargs="*", default=[1000.0], help="timer rates [Hz]")
    parser.add_argument("--rounds", type=int, default=2, help="runs of each executor, alternating")
    args = parser.parse_args(argv)
    runs = []
    for rate_hz in args.rate:
        for _ in range(args.rounds):
            for kind in EXECUTORS:
                runs.append(pubsub(kind, rate_hz, args.duration))
    rows = []
    for rate_hz in args.rate:
        for kind in EXECUTORS:
            mine = [r for r in runs if r["executor"] == kind and r["rate_hz"] == rate_hz]
            rows.append({key: (statistics.median(r[key] for r in mine) if isinstance(mine[0][key], float) else mine[0][key])
                         for key in mine[0]})
    load = os.getloadavg()[0]
    lines = [f"Timer publisher and subscriber, two nodes in one process, {args.duration:g} s per run, median of "
             f"{args.rounds} alternating runs; load average {load:.2f} on {os.cpu_count()} CPUs.", "",
             "| executor | rate [Hz] | CPU [share of a core] | received [1/s] | latency p50 [ms] | latency p99 [ms] |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['executor']} | {r['rate_hz']:g} | {r['cpu_fraction']:.2f} | {r['received_per_s']:.0f} | "
                     f"{r['latency_p50_ms']:.2f} | {r['latency_p99_ms']:.2f} |")
    (BENCH / "executor_bench.json").write_text(json.dumps({"runs": runs, "rows": rows, "load_average_1min": load},
                                                          indent=1), encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
