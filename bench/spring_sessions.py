"""The hand spring evaluated in the physics, judged from recordings: follow error, lag, sag, band share, clamp share, tuned Cf.

Each session is one composed replay on simulated time in a fresh process (bench/lockstep_replay.py's
run_session); the recording is read with rosbags. Writes bench/spring_report.md and
bench/spring_results.json.

Run:  .venv/bin/python bench/spring_sessions.py [--only peg_in_hole hinge_door hand_held] [--hold peg_in_hole]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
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


def run_child(bag: str, record: Path, table: Path, hold: bool = False) -> None:
    import rclpy
    from rclpy.context import Context

    from virdas_ros.graph import ComposedGraph, GraphOptions
    from virdas_ros.ros.dds_profile import use_graph_dds_profile

    scene, _ = SESSIONS[bag]
    use_graph_dds_profile()
    context = Context()
    rclpy.init(context=context)
    try:
        graph = ComposedGraph(GraphOptions(scene=REPO / "scenes" / scene, bag=BAGS.get(bag, REPO / "bags" / f"{bag}.mcap"),
                                           record=record, experience_table=table,
                                           extra_parameters={"physics": {"spring_extrapolate": not hold}}), context)
        try:
            graph.run()
        finally:
            graph.close()
    finally:
        rclpy.try_shutdown(context=context)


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
    parser.add_argument("--child", nargs=4, metavar=("BAG", "RECORD", "TABLE", "HOLD"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        run_child(args.child[0], Path(args.child[1]), Path(args.child[2]), args.child[3] == "hold")
        return 0
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        runs = [(bag, hold) for bag in args.only or ["peg_in_hole", "hinge_door", "hand_held"]
                for hold in ((False, True) if bag in args.hold else (False,))]
        for bag, hold in runs:
            label = f"{bag}, target held" if hold else bag
            record, table = Path(scratch) / f"{bag}-{hold}.mcap", Path(scratch) / f"{bag}-{hold}.json"
            subprocess.run([sys.executable, __file__, "--child", bag, str(record), str(table),
                            "hold" if hold else "extrapolate"], check=True, capture_output=True, text=True)
            results[label] = session_metrics(bag, record)
            print(label, json.dumps(results[label]), file=sys.stderr)
    (REPO / "bench" / "spring_results.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    lines = ["# The hand spring evaluated in the physics", "",
             "Composed replays on simulated time, one fresh process each. Made by "
             "`.venv/bin/python bench/spring_sessions.py`; figures in `bench/spring_results.json`.", "",
             "| session | part | held free [s] | follow RMS [mm] | max [mm] | lag [ms] | sag at rest [mm] | "
             "band (evaluated) | clamp | Cf free / constrained [N/m] | rollbacks | door swing [deg] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for bag, row in results.items():
        follow = row.get("follow") or {}
        lines.append(
            f"| {bag} | {row['part']} | {row.get('held_free_s', math.nan):.2f} | "
            f"{1e3 * follow.get('rms_m', math.nan):.2f} | {1e3 * follow.get('max_m', math.nan):.2f} | "
            f"{1e3 * follow.get('lag_s', math.nan):.0f} | {1e3 * row.get('sag_at_rest_m', math.nan):.2f} | "
            f"{100 * row.get('band_share', math.nan):.0f} % of {row.get('evaluated', 0)} | "
            f"{100 * row.get('clamp_share', math.nan):.0f} % | {row.get('cf_free_n_per_m', math.nan):.4g} / "
            f"{row.get('cf_constrained_n_per_m', math.nan):.4g} | {row['rollbacks']} | "
            f"{row.get('door_swing_deg', math.nan):.1f} |")
    (REPO / "bench" / "spring_report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
