"""The hand spring evaluated in the physics, judged from recordings: follow error, lag, sag, band share, clamp share, tuned Cf.

Each session is replayed on simulated time (lockstep) in two layouts, each run in a fresh process on a
ROS domain of its own (virdas_ros.testing.ros_harness.free_domain_id): ``composed``, every node in
one process (virdas_ros.session.graph.ComposedGraph), and ``separate``, one process per node
(virdas_ros.session.launch.ProcessGraph, as test/e2e/test_separate_processes.py starts it). The recording
is read with rosbags. Writes bench/spring_report.md and bench/spring_results.json.

Run:  .venv/bin/python bench/spring_sessions.py [--only peg_in_hole hinge_door hand_held] [--hold peg_in_hole]
                                                [--layouts composed separate]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from lockstep_replay import SESSIONS, held_in_free_space, read_recording  # noqa: E402

from virdas_ros.report.follow import follow_metrics  # noqa: E402

SESSIONS = dict(SESSIONS, hand_held=("peg_in_hole.yaml", "peg"))
BAGS = {"hand_held": REPO / "test" / "fixtures" / "hand_held_peg.mcap"}
BAND_NOT_EVALUATED, BAND_IN = 0, 2
KIND_GRASPED, KIND_UNGRASPED, KIND_ROLLBACK = 8, 9, 10
HINGE_POST_XY_M = (-0.08, 0.02)
LAYOUTS = {"composed": "composed", "separate": "one process per node"}
# One process per node: the player waits this long for the recorder to discover every topic, and
# the clock runs on this long after the last message (test/e2e/test_separate_processes.py).
SEPARATE_DELAY_S, SEPARATE_TAIL_S = 4.0, 1.0
SEPARATE_DEADLINE_S = 900.0  # a guard against a graph that stopped, not a pace


def bag_path(bag: str) -> Path:
    return BAGS.get(bag, REPO / "bags" / f"{bag}.mcap")


def run_child(bag: str, record: Path, table: Path, hold: bool = False) -> None:
    """One composed replay on simulated time, in this process, on a domain no other process holds."""
    import rclpy
    from rclpy.context import Context

    from virdas_ros.session.graph import ComposedGraph, GraphOptions
    from virdas_ros.ros.dds_profile import use_graph_dds_profile
    from virdas_ros.testing.ros_harness import free_domain_id

    scene, _ = SESSIONS[bag]
    use_graph_dds_profile()
    with free_domain_id() as domain_id:
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
        try:
            graph = ComposedGraph(GraphOptions(scene=REPO / "scenes" / scene, bag=bag_path(bag),
                                               record=record, experience_table=table,
                                               extra_parameters={"physics": {"spring_extrapolate": not hold}}), context)
            try:
                graph.run()
            finally:
                graph.close()
        finally:
            rclpy.try_shutdown(context=context)


def run_separate_child(bag: str, record: Path, table: Path, hold: bool = False) -> None:
    """One replay on simulated time with one process per node, started and stopped as
    test/e2e/test_separate_processes.py does, on a domain no other process holds."""
    from virdas_ros.session.launch import ProcessGraph
    from virdas_ros.testing.ros_harness import ros_graph

    scene = str(REPO / "scenes" / SESSIONS[bag][0])
    logs = record.with_suffix(".logs")
    with ros_graph() as harness:
        graph = ProcessGraph({
            "session_recorder": {"output": str(record), "all": True},
            "constraint_manager": {"scene": scene},
            "stiffness_controller": {"scene": scene, "experience_table": str(table)},
            "physics": {"scene": scene, "spring_extrapolate": not hold},
            "bag_player": {"bag": str(bag_path(bag)), "delay_s": SEPARATE_DELAY_S,
                           "lockstep_tail_s": SEPARATE_TAIL_S},
        }, logs, env=harness.env(), simulated_time=True)
        graph.start()
        try:
            # The player exits when the recording and the tail have played.
            player = graph.node("bag_player").process
            if not harness.spin_until(lambda: player.poll() is not None, SEPARATE_DEADLINE_S):
                raise RuntimeError(f"the player did not finish within {SEPARATE_DEADLINE_S:.0f} s")
            if player.poll() != 0:
                raise RuntimeError((logs / "bag_player.log").read_text()[-2000:])
            harness.spin_for(0.5)  # the last states reach the recorder
        finally:
            codes = graph.stop()
    failed = {name: (code, (logs / f"{name}.log").read_text()[-2000:]) for name, code in codes.items() if code}
    if failed:
        raise RuntimeError(f"nodes failed: {failed}")


def read_stiffness(path: Path) -> dict[str, np.ndarray]:
    """The stiffness states of a recording: stamp, part, grasped, band, clamp, Cf used."""
    from rosbags.highlevel import AnyReader

    rows = []
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic == "/assembly/stiffness"]
        for connection, _, raw in reader.messages(connections=connections):
            m = reader.deserialize(raw, connection.msgtype)
            rows.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.part, m.grasped, int(m.band),
                         bool(m.clamp_active), float(m.force_stiffness_n_per_m), bool(m.constrained)))
    return rows


def session_metrics(bag: str, record: Path) -> dict[str, object]:
    _, part = SESSIONS[bag]
    recording = read_recording(record, part)
    events = recording["events"]
    interval = held_in_free_space(events, float(recording["part_t"][-1]))
    result: dict[str, object] = {"part": part, "rollbacks": sum(kind == KIND_ROLLBACK for _, kind in events)}
    if interval is None:
        return result
    start_s, end_s = interval
    follow = follow_metrics(recording["hand_t"], recording["hand_p"], recording["part_t"], recording["part_com"],
                            start_s, end_s)
    result["held_free_s"] = end_s - start_s
    result["follow"] = follow.__dict__
    # sag at rest: where the hand stood still (< 2 mm/s) in free space, the part's height below the hand's
    hand_t, hand_p = recording["hand_t"], recording["hand_p"]
    part_t, part_com = recording["part_t"], recording["part_com"]
    inside = (part_t >= start_s) & (part_t <= end_s)
    times = part_t[inside]
    hand_at = np.stack([np.interp(times, hand_t, hand_p[:, k]) for k in range(3)], axis=1)
    hand_speed = np.linalg.norm(np.gradient(hand_at, times, axis=0), axis=1) if times.size > 2 else np.zeros(0)
    relative_z = (part_com[inside][:, 2] - part_com[inside][0, 2]) - (hand_at[:, 2] - hand_at[0, 2])
    rest = hand_speed < 0.002
    result["rest_samples"] = int(np.count_nonzero(rest))
    result["sag_at_rest_m"] = float(max(0.0, -relative_z[rest].min())) if np.any(rest) else math.nan
    states = read_stiffness(record)
    held = [r for r in states if r[2] and r[1] == part]
    evaluated = [r for r in held if r[3] != BAND_NOT_EVALUATED]
    free_evaluated = [r for r in evaluated if not r[6]]
    result["band_share"] = sum(r[3] == BAND_IN for r in evaluated) / len(evaluated) if evaluated else math.nan
    result["band_share_free"] = (sum(r[3] == BAND_IN for r in free_evaluated) / len(free_evaluated)
                                 if free_evaluated else math.nan)
    result["evaluated"] = len(evaluated)
    result["clamp_share"] = sum(r[4] for r in held) / len(held) if held else math.nan
    result["cf_free_n_per_m"] = next((r[5] for r in reversed(held) if not r[6]), math.nan)
    result["cf_constrained_n_per_m"] = next((r[5] for r in reversed(held) if r[6]), math.nan)
    if bag == "hinge_door":
        from virdas_ros.report.session import read_session

        session = read_session(record)
        release_s = next(e.time_s for e in session.events if e.kind == "ungrasped")
        grasp_s = next(e.time_s for e in session.events if e.kind == "grasped")

        def angle_deg(point):
            return math.degrees(math.atan2(point[1] - HINGE_POST_XY_M[1], point[0] - HINGE_POST_XY_M[0]))
        result["door_swing_deg"] = angle_deg(session.pose_at(release_s)["door"][0]) - angle_deg(
            session.pose_at(grasp_s)["door"][0])
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", choices=sorted(SESSIONS), help="these sessions only")
    parser.add_argument("--hold", nargs="*", choices=sorted(SESSIONS), default=[],
                        help="also run these sessions with the target held between springs (physics "
                        "spring_extrapolate:=false)")
    parser.add_argument("--layouts", nargs="+", choices=list(LAYOUTS), default=list(LAYOUTS),
                        help="composed (one process), separate (one process per node); default both")
    parser.add_argument("--child", nargs=5, metavar=("LAYOUT", "BAG", "RECORD", "TABLE", "HOLD"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:  # one session in a fresh process, so that each run starts from nothing
        layout, bag, record, table, hold = args.child
        child = run_child if layout == "composed" else run_separate_child
        child(bag, Path(record), Path(table), hold == "hold")
        return 0
    results: dict[str, dict[str, dict[str, object]]] = {layout: {} for layout in args.layouts}
    with tempfile.TemporaryDirectory() as scratch:
        runs = [(layout, bag, hold) for layout in args.layouts
                for bag in args.only or ["peg_in_hole", "hinge_door", "hand_held"]
                for hold in ((False, True) if bag in args.hold else (False,))]
        for layout, bag, hold in runs:
            label = f"{bag}, target held" if hold else bag
            stem = Path(scratch) / f"{layout}-{bag}-{hold}"
            record, table = stem.with_suffix(".mcap"), stem.with_suffix(".json")
            started = time.monotonic()
            completed = subprocess.run([sys.executable, __file__, "--child", layout, bag, str(record), str(table),
                                        "hold" if hold else "extrapolate"], capture_output=True, text=True)
            if completed.returncode:
                print(completed.stdout[-4000:], completed.stderr[-4000:], file=sys.stderr)
                completed.check_returncode()
            wall_s = time.monotonic() - started
            results[layout][label] = {**session_metrics(bag, record), "wall_s": wall_s}
            print(f"{layout} {label} ({wall_s:.0f} s)", json.dumps(results[layout][label]), file=sys.stderr)
    (REPO / "bench" / "spring_results.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    write_report(results, args)
    return 0


def write_report(results: dict[str, dict[str, dict[str, object]]], args: argparse.Namespace) -> None:
    command = " ".join(["`.venv/bin/python bench/spring_sessions.py",
                        *([f"--only {' '.join(args.only)}"] if args.only else []),
                        *([f"--hold {' '.join(args.hold)}"] if args.hold else []),
                        *([f"--layouts {' '.join(args.layouts)}"] if args.layouts != list(LAYOUTS) else [])]) + "`"
    described = {"composed": "composed (every node in one process, `virdas_ros.session.graph.ComposedGraph`)",
                 "separate": "one process per node (`virdas_ros.session.launch.ProcessGraph`, started as "
                             "`test/e2e/test_separate_processes.py` does: the player starts "
                             f"{SEPARATE_DELAY_S:g} s after the recorder, the clock runs {SEPARATE_TAIL_S:g} s on "
                             "after the last message)"}
    layouts = [described[layout] for layout in results]
    lines = ["# The hand spring evaluated in the physics", "",
             "Replays on simulated time (lockstep), each in a fresh process on a ROS domain of its own; layout"
             f"{'s' if len(layouts) > 1 else ''}: {' and '.join(layouts)}. The recording is read with rosbags "
             f"(`session_metrics`). Made by {command}; figures (and each run's wall seconds) in "
             "`bench/spring_results.json`.", "",
             "| layout | session | part | held free [s] | follow RMS [mm] | max [mm] | lag [ms] | sag at rest [mm] | "
             "band (evaluated) | clamp | Cf free / constrained [N/m] | rollbacks | door swing [deg] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for layout, rows in results.items():
        for bag, row in rows.items():
            lines.append(f"| {LAYOUTS[layout]} | " + table_row(bag, row))
    (REPO / "bench" / "spring_report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def table_row(bag: str, row: dict[str, object]) -> str:
    follow = row.get("follow") or {}
    return (f"{bag} | {row['part']} | {row.get('held_free_s', math.nan):.2f} | "
            f"{1e3 * follow.get('rms_m', math.nan):.2f} | {1e3 * follow.get('max_m', math.nan):.2f} | "
            f"{1e3 * follow.get('lag_s', math.nan):.0f} | {1e3 * row.get('sag_at_rest_m', math.nan):.2f} | "
            f"{100 * row.get('band_share', math.nan):.0f} % of {row.get('evaluated', 0)} | "
            f"{100 * row.get('clamp_share', math.nan):.0f} % | {row.get('cf_free_n_per_m', math.nan):.4g} / "
            f"{row.get('cf_constrained_n_per_m', math.nan):.4g} | {row['rollbacks']} | "
            f"{row.get('door_swing_deg', math.nan):.1f} |")


if __name__ == "__main__":
    sys.exit(main())
