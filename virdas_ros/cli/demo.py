"""The main job: replay a shipped assembly recording through the whole graph and report on it."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO_DIR = Path(__file__).resolve().parents[2]
DEFAULT_SCENE = REPO_DIR / "scenes" / "peg_in_hole.yaml"
DEFAULT_BAG = REPO_DIR / "bags" / "peg_in_hole.mcap"


def add_parser(subparsers) -> None:
    from virdas_ros.physics.interface import MODES  # numpy: loaded only when this command's parser is built

    parser = subparsers.add_parser(
        "demo", help="replay a shipped assembly session through the graph and write a session report",
        description="Replays bags/peg_in_hole.mcap through the whole graph composed in one process "
        "(bag player, constraint manager, stiffness controller, physics, session recorder), in physical "
        "and then in geometric mode, and writes each session's MCAP file and a markdown report with plots "
        "and renders into the output folder.")
    parser.add_argument("--out", type=Path, default=Path(os.environ.get("VIRDAS_DEMO_OUT", "out/demo")),
                        help="output folder (default out/demo, or $VIRDAS_DEMO_OUT)")
    parser.add_argument("--scene", type=Path, default=DEFAULT_SCENE, help=f"scene (default {DEFAULT_SCENE.name})")
    parser.add_argument("--bag", type=Path, default=DEFAULT_BAG, help=f"recording (default {DEFAULT_BAG.name})")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from virdas_ros.cli.run import run_session
    from virdas_ros.report.session import read_session
    from virdas_ros.report.writer import write_report

    started = time.monotonic()
    args.out.mkdir(parents=True, exist_ok=True)
    reports = []
    for mode in args.modes:
        folder = args.out / mode
        folder.mkdir(parents=True, exist_ok=True)
        recording = folder / "session.mcap"
        print(f"[demo] {mode} session: {args.scene.name} with {args.bag.name} -> {recording}", file=sys.stderr)
        summary = run_session(args.scene, bag=args.bag, mode=mode, record=recording,
                              experience_table=folder / "experience_table.json", progress=True)
        print(f"[demo] writing the {mode} report", file=sys.stderr)
        summary = {"mode": mode, "scene": str(args.scene), "input": str(args.bag), **summary}
        report = write_report(read_session(recording), folder, args.scene, summary)
        reports.append((mode, summary, report))
    index = args.out / "report.md"
    lines = ["# VIRDAS-ROS demo", "",
             f"Scene `{args.scene}`, recording `{args.bag}`, replayed through the composed graph.", ""]
    for mode, summary, report in reports:
        lines += [f"- [{mode} mode]({report.relative_to(args.out)}): joints {summary['joints']}"]
    index.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"\ndemo finished in {time.monotonic() - started:.0f} s")
    for mode, summary, report in reports:
        print(f"  {mode:9s} joints: {summary['joints']}; " + "; ".join(
            f"{k.split(' ')[0]} at {v}" for k, v in summary.items() if k.endswith("position [m]")))
        print(f"  {'':9s} report: {report}  recording: {summary['recording']}")
    print(f"index: {index}")
    return 0
