"""Replays on simulated time: every shipped bag through the composed graph, twice, one run beside busy loops.

For each bag: whether the two runs' part states are bitwise identical at every stamp, how closely the
held part followed the hand's displacement while it was held in free space (on the session's own
clock, the header stamps, read with rosbags as an independent reader), and the real-time factor each
run reached (simulated seconds over wall seconds). Writes bench/lockstep_report.md and
bench/lockstep_results.json.

Run:  .venv/bin/python bench/lockstep_replay.py [--busy-loops 2] [--only peg_in_hole ...]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from virdas_ros.report.follow import follow_metrics, read_follow_series  # noqa: E402

BENCH = REPO / "bench"
# bag -> (scene, the part the hand holds)
SESSIONS = {
    "peg_in_hole": ("peg_in_hole.yaml", "peg"),
    "slider": ("hinge_slider.yaml", "slider"),
    "hinge_door": ("hinge_slider.yaml", "door"),
    "mechanism": ("mechanism.yaml", "slider"),
}
KIND_CAPTURED, KIND_JOINT_FORMED, KIND_GRASPED, KIND_UNGRASPED = 0, 1, 8, 9


def run_session(bag: str, record: Path, experience_table: Path) -> dict[str, float]:
    """One composed replay on simulated time, in this process; wall and simulated seconds."""
    import rclpy
    from rclpy.context import Context

    from virdas_ros.session.graph import ComposedGraph, GraphOptions
    from virdas_ros.ros.dds_profile import use_graph_dds_profile

    scene, _ = SESSIONS[bag]
    use_graph_dds_profile()
    context = Context()
    rclpy.init(context=context)
    try:
        graph = ComposedGraph(GraphOptions(scene=REPO / "scenes" / scene, bag=REPO / "bags" / f"{bag}.mcap",
                                           record=record, experience_table=experience_table), context)
        try:
            wall_s = graph.run()
            simulated_s = graph.nodes["physics"].engine.time
        finally:
            graph.close()
    finally:
        rclpy.try_shutdown(context=context)
    return {"wall_s": wall_s, "simulated_s": simulated_s}


def read_recording(path: Path, part: str) -> dict[str, object]:
    """Every part state's poses by header stamp [ns] (for the bitwise comparison), and the follow series
    of ``part`` (hand poses, its centre of mass, the events), both read with rosbags."""
    from rosbags.highlevel import AnyReader

    states = {}
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic == "/parts/states"]
        for connection, _, raw in reader.messages(connections=connections):
            message = reader.deserialize(raw, connection.msgtype)
            stamp_ns = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            states[stamp_ns] = tuple((p.name, p.pose.position.x, p.pose.position.y, p.pose.position.z,
                                      p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                                      p.pose.orientation.w) for p in message.parts)
    series = read_follow_series(path, part)
    return {"states": states, "series": series, "hand_t": series.hand_time_s, "hand_p": series.hand_position_m,
            "part_t": series.part_time_s, "part_com": series.part_com_m, "events": series.events}


def held_in_free_space(events: list[tuple[float, int]], end_s: float) -> tuple[float, float] | None:
    """From the first grasp to the first capture, joint or release after it."""
    grasps = [t for t, kind in events if kind == KIND_GRASPED]
    if not grasps:
        return None
    ends = [t for t, kind in events if kind in (KIND_CAPTURED, KIND_JOINT_FORMED, KIND_UNGRASPED) and t > grasps[0]]
    return grasps[0], min(ends, default=end_s)


def busy_loops(count: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--busy-loops", type=int, default=2, help="busy loops beside the second run (default 2)")
    parser.add_argument("--only", nargs="*", choices=sorted(SESSIONS), help="these bags only")
    parser.add_argument("--child", nargs=3, metavar=("BAG", "RECORD", "TABLE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:  # one session in a fresh process, so that each run starts from nothing
        print(json.dumps(run_session(args.child[0], Path(args.child[1]), Path(args.child[2]))))
        return 0
    results = {"busy_loops": args.busy_loops, "cpu_count": os.cpu_count(), "load_average_before": os.getloadavg(),
               "bags": {}}
    with tempfile.TemporaryDirectory() as scratch:
        for bag in args.only or list(SESSIONS):
            _, part = SESSIONS[bag]
            runs = []
            for index in range(2):
                record, table = Path(scratch) / f"{bag}-{index}.mcap", Path(scratch) / f"{bag}-{index}.json"
                loops = busy_loops(args.busy_loops) if index == 1 else []
                try:
                    output = subprocess.run([sys.executable, __file__, "--child", bag, str(record), str(table)],
                                            check=True, capture_output=True, text=True).stdout
                finally:
                    for loop in loops:
                        loop.kill()
                        loop.wait()
                timing = json.loads(output.strip().splitlines()[-1])
                runs.append((timing, read_recording(record, part)))
                print(f"{bag} run {index + 1}: {timing['simulated_s']:.2f} s simulated in {timing['wall_s']:.2f} s",
                      file=sys.stderr)
            (first_timing, first), (second_timing, second) = runs
            common = sorted(set(first["states"]) & set(second["states"]))
            differing = sum(first["states"][stamp] != second["states"][stamp] for stamp in common)
            series = first["series"]
            interval = held_in_free_space(series.events, float(series.part_time_s[-1]))
            metrics = (follow_metrics(series.hand_time_s, series.hand_position_m, series.part_time_s, series.part_com_m,
                                      *interval) if interval else None)
            results["bags"][bag] = {
                "part": part, "stamps": [len(first["states"]), len(second["states"])], "common_stamps": len(common),
                "differing_stamps": differing,
                "identical": differing == 0 and len(first["states"]) == len(second["states"]) == len(common),
                "real_time_factor": [t["simulated_s"] / t["wall_s"] for t in (first_timing, second_timing)],
                "held_free_s": None if interval is None else interval[1] - interval[0],
                "follow": None if metrics is None else metrics.__dict__,
            }
    (BENCH / "lockstep_results.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    write_report(results)
    print(f"wrote {BENCH / 'lockstep_report.md'}", file=sys.stderr)
    return 0


def write_report(results: dict) -> None:
    lines = ["# Replays on simulated time", "",
             "Every shipped bag replayed twice through the composed graph on simulated time (the default of "
             "`virdas run --bag`), the second run with "
             f"{results['busy_loops']} busy loops (`python3 -c \"while True: pass\"`) beside it, on a "
             f"{results['cpu_count']}-core machine (load average before: "
             f"{', '.join(f'{v:.2f}' for v in results['load_average_before'])}). Made by "
             "`.venv/bin/python bench/lockstep_replay.py`; figures in `bench/lockstep_results.json`.", "",
             "Follow error: the held part's centre-of-mass displacement since the grasp against the hand's, "
             "while held in free space (grasp to the first capture, joint or release), at the part states' "
             "stamps on the session's own clock; lag: the delay of the hand's displacement that fits best "
             "(5 ms grid). Real-time factor: simulated over wall seconds of the run.", "",
             "| bag | part | states (run 1 / 2) | bitwise identical | held in free space [s] | follow RMS [mm] | "
             "follow max [mm] | lag [ms] | real-time factor (run 1 / run 2, beside the busy loops) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for bag, row in results["bags"].items():
        follow = row["follow"] or {}

        def mm(key: str) -> str:
            return f"{1e3 * follow[key]:.2f}" if key in follow else "-"
        identical = "yes" if row["identical"] else f"no ({row['differing_stamps']} stamps differ)"
        lines.append(f"| {bag} | {row['part']} | {row['stamps'][0]} / {row['stamps'][1]} | {identical} | "
                     f"{row['held_free_s'] or float('nan'):.2f} | {mm('rms_m')} | {mm('max_m')} | "
                     f"{1e3 * follow.get('lag_s', float('nan')):.0f} | "
                     f"{row['real_time_factor'][0]:.2f} / {row['real_time_factor'][1]:.2f} |")
    (BENCH / "lockstep_report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    sys.exit(main())
