"""Rediscovery after a crash: how soon a restarted process hears the graph, and the graph hears it.

Usage::

    .venv/bin/python bench/rediscovery.py                 # the report: bench/rediscovery_report.md (about 6 min)
    .venv/bin/python bench/rediscovery.py --restarts 3 --out-dir /tmp/rd   # a smoke run
    .venv/bin/python bench/rediscovery.py --report-only   # the report again from bench/rediscovery_results.json

    .venv/bin/python bench/rediscovery.py --profiles shm loopback   # two of the three profiles

What it runs, on a private ROS domain (``free_domain_id``), for each DDS profile (``--profiles``:
``defaults``, Fast DDS's defaults with rmw_fastrtps's LOCALHOST transports, shared memory and
UDP; ``shm``, the graph's timing with those transports, the graph's one-host transport before
``fastdds_loopback.xml``; ``loopback``, the graph's one-host profile, UDP on 127.0.0.1 only) and
each load (none, then one busy loop per core): ``--peers`` long-lived peer processes and one victim.
Every process publishes a 100 Hz stream on its own topic (RELIABLE, KEEP_LAST 1000, VOLATILE:
the graph's STREAM_QOS) and subscribes to all the others, as the graph's nodes do. The victim is
SIGKILLed and restarted ``--restarts`` times, ``--restart-period-s`` (7.5 s) apart (as the kill drill
``test/distributed/test_kill_restart.py`` kills each node).

Measured for each restart, from the moment the victim's node is built:

- *victim hears all*: when it has received a message from every peer;
- *all hear victim*: when every peer has received a message from the new victim (each victim
  message carries its node's build time, so the peers tell the instances apart).

A restart whose victim has not heard (or been heard by) every peer within the deadline
(``--deadline-s``, 4 s) counts as missed: its time is not in the percentiles. This is a
benchmark, never a timed test; the profiles run in the same invocation, so they meet the same
machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from virdas_ros.report.tables import markdown_table
from virdas_ros.ros.dds_profile import PROFILE_VARIABLES, transport_environment

BENCH = Path(__file__).resolve().parent
STREAM_PERIOD_S = 0.01
RESTART_PERIOD_S = 7.5
# Name -> (label in the report, the variables of that profile).
PROFILES = {
    "defaults": ("Fast DDS defaults, SHM + UDP", {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}),
    "shm": ("graph timing, SHM + UDP", transport_environment("shm")),
    "loopback": ("graph profile, UDP loopback", transport_environment("loopback")),
}


# --- the peer process -----------------------------------------------------------------------------

def _peer(index: int, peers: int, duration_s: float, deadline_s: float, victim: bool, log_path: Path) -> int:
    """One process: publish /rd<index> at 100 Hz, subscribe to every other /rd<j>, log what it hears.

    The victim writes one JSON line once it heard every peer or its deadline passed. A peer
    writes a JSON line the first time it hears each victim instance.
    """
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    stream_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
    rclpy.init()
    node = Node(f"rediscovery_{'victim' if victim else index}")
    built_wall_s = time.time()
    publisher = node.create_publisher(Float64, f"/rd{index}", stream_qos)
    first_heard_s: dict[int, float] = {}
    victim_instances_heard: set[float] = set()
    log = log_path.open("a", encoding="utf-8")

    def keeper(source: int):
        def keep(message) -> None:
            now_wall_s = time.time()
            first_heard_s.setdefault(source, now_wall_s - built_wall_s)
            if source == peers and message.data not in victim_instances_heard:  # a victim instance, by build time
                victim_instances_heard.add(message.data)
                log.write(json.dumps({"peer": index, "victim_built_s": message.data,
                                      "heard_after_s": now_wall_s - message.data}) + "\n")
                log.flush()
        return keep

    sources = [j for j in range(peers + 1) if j != index]
    for source in sources:  # the node keeps its subscriptions
        node.create_subscription(Float64, f"/rd{source}", keeper(source), stream_qos)
    node.create_timer(STREAM_PERIOD_S, lambda: publisher.publish(Float64(data=built_wall_s if victim else 0.0)))
    reported = False
    while time.time() - built_wall_s < duration_s:
        rclpy.spin_once(node, timeout_sec=0.05)
        waited_s = time.time() - built_wall_s
        if victim and not reported and (len(first_heard_s) == len(sources) or waited_s > deadline_s):
            reported = True
            log.write(json.dumps({"victim_built_s": built_wall_s, "heard_s": first_heard_s,
                                  "sources": len(sources)}) + "\n")
            log.flush()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# --- one configuration ----------------------------------------------------------------------------

def _environment(domain_id: int, profile: str) -> dict[str, str]:
    environment = {k: v for k, v in os.environ.items() if k not in PROFILE_VARIABLES}
    environment.update(PROFILES[profile][1], ROS_DOMAIN_ID=str(domain_id))
    return environment


def run_configuration(profile: str, busy_loops: int, peers: int, restarts: int, deadline_s: float,
                      work_dir: Path, restart_period_s: float = RESTART_PERIOD_S) -> dict:
    """Peers up, the victim killed and restarted ``restarts`` times; the parsed logs."""
    from virdas_ros.testing.ros_harness import free_domain_id

    work_dir.mkdir(parents=True, exist_ok=True)
    peer_log, victim_log = work_dir / "peers.jsonl", work_dir / "victim.jsonl"
    for path in (peer_log, victim_log):
        path.unlink(missing_ok=True)
    me = [sys.executable, str(Path(__file__).resolve())]
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy_loops)]
    with free_domain_id() as domain_id:
        environment = _environment(domain_id, profile)
        duration_s = 4.0 + restarts * restart_period_s + 4.0
        common = ["--peers", str(peers), "--deadline-s", str(deadline_s)]
        peer_processes = [subprocess.Popen(me + ["--child-peer", str(i), "--duration-s", str(duration_s),
                                                 "--log", str(peer_log)] + common, env=environment)
                          for i in range(peers)]
        try:
            time.sleep(4.0)  # the peers discover each other (this run's start, not a measured restart)
            for _ in range(restarts):
                victim = subprocess.Popen(me + ["--child-peer", str(peers), "--victim", "--duration-s", "100",
                                                "--log", str(victim_log)] + common, env=environment)
                time.sleep(restart_period_s)
                victim.send_signal(signal.SIGKILL)
                victim.wait()
            for process in peer_processes:
                try:
                    process.wait(timeout=duration_s + 30.0)
                except subprocess.TimeoutExpired:  # killed below; what it logged still counts
                    print(f"a peer did not end {duration_s + 30.0:g} s after its start: killed", flush=True)
        finally:
            for process in peer_processes + burners:
                if process.poll() is None:
                    process.kill()
                    process.wait()
    victims = [json.loads(line) for line in victim_log.read_text().splitlines()] if victim_log.exists() else []
    heard = [json.loads(line) for line in peer_log.read_text().splitlines()] if peer_log.exists() else []
    rows = restart_rows(victims, heard, peers, deadline_s)
    return {"profile": PROFILES[profile][0], "busy_loops": busy_loops,
            "peers": peers, "restarts_run": restarts, "restarts_reported": len(rows), "rows": rows}


def restart_rows(victims: list[dict], heard: list[dict], peers: int, deadline_s: float) -> list[dict]:
    """One row per victim instance that reported: when it heard every peer, and when every peer
    heard it [s from its node's build], None when not all within ``deadline_s``.

    ``victims``: the victim's reports (``victim_built_s``, ``heard_s`` {peer: s}, ``sources``);
    ``heard``: the peers' first receptions of each instance (``victim_built_s``, ``heard_after_s``).
    """
    rows = []
    for record in victims:
        built_s, heard_s = record["victim_built_s"], record["heard_s"]
        hears_all = max(heard_s.values()) if heard_s and len(heard_s) == record["sources"] else None
        by_peers = [h["heard_after_s"] for h in heard if abs(h["victim_built_s"] - built_s) < 1e-6]
        heard_by_all = max(by_peers) if len(by_peers) == peers else None
        rows.append({"victim_built_s": built_s,
                     "victim_hears_all_s": hears_all if hears_all is not None and hears_all <= deadline_s else None,
                     "all_hear_victim_s": heard_by_all if heard_by_all is not None and heard_by_all <= deadline_s else None,
                     "victim_heard_after_s": heard_s, "peers_heard_after_s": by_peers})
    return rows


# --- the report -----------------------------------------------------------------------------------

def summary(values: list[float | None]) -> list[object]:
    measured = np.array([v for v in values if v is not None])
    missed = sum(v is None for v in values)
    if measured.size == 0:
        return [None, None, None, missed]
    return [float(np.median(measured)), float(np.percentile(measured, 90)), float(measured.max()), missed]


def write_report(results: dict, out_dir: Path) -> Path:
    rows = []
    for configuration in results["configurations"]:
        missing = configuration["restarts_run"] - configuration["restarts_reported"]
        for what in ("victim_hears_all_s", "all_hear_victim_s"):
            values = [row[what] for row in configuration["rows"]] + [None] * missing
            rows.append([configuration["profile"], configuration["busy_loops"], what.replace("_s", "").replace("_", " "),
                         len(values)] + summary(values))
    lines = [
        "# Rediscovery after a crash: Fast DDS defaults against the graph's profiles",
        "",
        f"Generated by `.venv/bin/python bench/rediscovery.py` on {results['machine']} ({results['cpus']} CPUs), "
        f"{results['date']}. {results['peers']} peers and a victim, each publishing 100 Hz (RELIABLE, KEEP_LAST 1000, "
        "VOLATILE) and subscribing to all the others; the victim SIGKILLed and restarted every "
        f"{results.get('restart_period_s', RESTART_PERIOD_S):g} s. Times from the "
        f"victim's node being built [s]; *missed*: not within {results['deadline_s']:g} s (or no report at all).",
        "",
        markdown_table(["profile", "busy loops", "measured", "restarts", "median [s]", "p90 [s]", "max [s]", "missed"], rows),
        "",
        "The graph's timing (`virdas_ros/ros/fastdds_graph.xml`, repeated in `fastdds_loopback.xml`): a reliable "
        "writer's heartbeat 0.1 s instead of 3 s, a participant announcement every 1 s instead of 3 s, 10 initial "
        "announcements instead of 5, and a lease of 10 s instead of 20 s. *SHM + UDP*: rmw_fastrtps's transports for "
        "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; *UDP loopback*: the graph's one-host profile "
        "(`fastdds_loopback.xml`: UDPv4 on 127.0.0.1 only, no shared memory, no data-sharing). "
        "`virdas_ros/ros/dds_profile.py` explains how the processes load them.",
        "",
        "What the two rows measure: *all hear victim* waits mostly for the peers' writers to repair the new volatile "
        "reader (the gap of samples it must skip), which the writer's heartbeat paces; *victim hears all* also waits "
        "for the endpoint discovery (SEDP) between the new participant and each peer. Fast DDS sends SEDP data as soon "
        "as it discovers a participant, and a peer that has not yet taken the new participant's announcement drops it; "
        "the builtin SEDP writers then resend at their own heartbeat, 1 s, a constant of Fast DDS (`edp_heartbeat_period` "
        "in `EDPSimple.cpp`) that no profile reaches, so a restarted process can still wait a second or two for some peers. "
        "The graph's timeouts are set for that: `resume_wait_s` (20 s) in the physics, the recovery deadlines (45 s) "
        "of the kill drill.",
        "",
    ]
    path = out_dir / "rediscovery_report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--peers", type=int, default=6, help="long-lived peer processes (default 6, as the graph)")
    parser.add_argument("--restarts", type=int, default=10, help="victim restarts per configuration (default 10)")
    parser.add_argument("--deadline-s", type=float, default=4.0, help="a restart not heard within this is missed")
    parser.add_argument("--busy-loops", type=int, nargs="+", default=[0, os.cpu_count() or 1],
                        help="the loads to run: busy-loop processes (default: none, then one per CPU)")
    parser.add_argument("--restart-period-s", type=float, default=RESTART_PERIOD_S,
                        help=f"seconds between the victim's restarts (default {RESTART_PERIOD_S:g}; longer on a loaded machine)")
    parser.add_argument("--profiles", nargs="+", choices=list(PROFILES), default=list(PROFILES),
                        help="the DDS profiles to compare (default: all three)")
    parser.add_argument("--out-dir", type=Path, default=BENCH)
    parser.add_argument("--report-only", action="store_true", help="rewrite the report from the results file")
    parser.add_argument("--child-peer", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--victim", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--duration-s", type=float, default=60.0, help=argparse.SUPPRESS)
    parser.add_argument("--log", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child_peer is not None:
        return _peer(args.child_peer, args.peers, args.duration_s, args.deadline_s, args.victim, args.log)

    results_path = args.out_dir / "rediscovery_results.json"
    if args.report_only:
        print(write_report(json.loads(results_path.read_text()), args.out_dir))
        return 0
    args.out_dir.mkdir(parents=True, exist_ok=True)
    configurations = []
    for busy_loops in args.busy_loops:
        for profile in args.profiles:
            print(f"{PROFILES[profile][0]}, {busy_loops} busy loops ...", flush=True)
            configurations.append(run_configuration(profile, busy_loops, args.peers, args.restarts, args.deadline_s,
                                                    Path(tempfile.mkdtemp(prefix="rediscovery-")), args.restart_period_s))
    results = {"machine": platform.node() or "this machine", "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d"),
               "peers": args.peers, "deadline_s": args.deadline_s, "restart_period_s": args.restart_period_s,
               "configurations": configurations}
    results_path.write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(write_report(results, args.out_dir))
    return 0


if __name__ == "__main__":
    sys.exit(main())
