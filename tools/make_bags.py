"""Regenerate the sample recordings in bags/: synthetic hand pose and glove sessions, one per assembly scene.

    .venv/bin/python tools/make_bags.py            # rewrite every bag in bags/
    .venv/bin/python tools/make_bags.py --check    # exit 1 if a shipped bag differs from a fresh one

Each session is a row of SESSIONS (motion parameters in metres and seconds, z up), so the
paths can be adjusted when the scenes' geometry settles.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from virdas_ros.bag.importer import write_session
from virdas_ros.bag.reader import BagReader
from virdas_ros.core.grasp import GraspDetector, SyntheticGlove
from virdas_ros.core.trajectory import ApproachInsertMotion, WaypointMotion, sample_motion

BAGS_DIR = Path(__file__).resolve().parent.parent / "bags"
SESSION_START_S = 1_735_689_600.0  # 2025-01-01T00:00:00Z: fixed, so regenerated bags are identical
RATE_HZ = 100.0


@dataclass(frozen=True)
class Session:
    """One synthetic assembly session: the hand path and when the glove grasps and releases."""

    motion: ApproachInsertMotion | WaypointMotion
    grasp_time_s: float
    release_time_s: float
    description: str


SESSIONS: dict[str, Session] = {
    # Peg in block (scenes/peg_in_block.yaml, imported from STEP): the geometry of peg_in_hole,
    # so the same path: grasp beside the block, lift, carry over the hole, insert, release.
    "peg_in_block": Session(
        WaypointMotion(waypoints_m=((0.05, 0.0, 0.015), (0.05, 0.0, 0.055), (0.0, 0.0, 0.055), (0.0, 0.0, 0.022)),
                       move_s=(1.0, 1.5, 2.0), hold_s=0.5, start_s=1.0, total_duration_s=8.5),
        grasp_time_s=0.8, release_time_s=7.5,
        description="peg-in-block (from STEP): grasp beside the block, lift, carry over the hole, insert, release"),
    # Peg in hole: start above the hole at 0.10 m, grasp, insert straight down along -z to 0.02 m, release.
    # Peg in hole: grasp the peg standing beside the block, lift it, carry it over the hole
    # (the insert is captured there), push it down into the hole, release.
    "peg_in_hole": Session(
        WaypointMotion(waypoints_m=((0.05, 0.0, 0.015), (0.05, 0.0, 0.055), (0.0, 0.0, 0.055), (0.0, 0.0, 0.022)),
                       move_s=(1.0, 1.5, 2.0), hold_s=0.5, start_s=1.0, total_duration_s=8.5),
        grasp_time_s=0.8, release_time_s=7.5,
        description="peg-in-hole: grasp beside the block, lift, carry over the hole, insert, release"),
    # Hinge: grasp the door leaf at its centre and swing it 60 degrees about the post's axis
    # (x = -0.08 m, y = 0.02 m), on a polyline of 10-degree chords around the hinge.
    "hinge_door": Session(
        WaypointMotion(waypoints_m=tuple((-0.08 + 0.035 * np.cos(np.radians(a)), 0.02 + 0.035 * np.sin(np.radians(a)), 0.04)
                                         for a in range(0, 70, 10)),
                       move_s=(0.5,) * 6, hold_s=0.0, start_s=1.0, total_duration_s=7.0),
        grasp_time_s=0.6, release_time_s=6.4,
        description="hinge: grasp the door at its centre, swing it 60 degrees about the post, release"),
    # Slider: grasp the carriage at the origin region and push it 0.05 m along +x, then release.
    "slider": Session(
        ApproachInsertMotion(start_m=(0.0, 0.0, 0.03), end_m=(0.05, 0.0, 0.03),
                             move_start_s=1.0, move_duration_s=2.0, total_duration_s=4.0),
        grasp_time_s=0.6, release_time_s=3.4,
        description="slider: grasp at x = 0, push along +x by 0.05 m, release"),
    # Mechanism: grasp the steel slider at its centre (x = 0.04 m, y = -0.10 m, z = 0.0285 m) and
    # drive it 0.04 m along its prismatic joint (+x, range +-0.06 m), then release; the other ten
    # parts stay on their joints.
    "mechanism": Session(
        WaypointMotion(waypoints_m=((0.04, -0.10, 0.0285), (0.08, -0.10, 0.0285)),
                       move_s=(2.0,), hold_s=0.0, start_s=1.0, total_duration_s=4.5),
        grasp_time_s=0.6, release_time_s=3.6,
        description="mechanism: grasp the slider, drive it 0.04 m along its prismatic joint (+x), release"),
}


def make_session(name: str, output: Path, overwrite: bool = True) -> int:
    session = SESSIONS[name]
    trajectory = sample_motion(session.motion, RATE_HZ)
    glove = SyntheticGlove(grasp_time_s=session.grasp_time_s, release_time_s=session.release_time_s,
                           total_duration_s=session.motion.duration_s)
    positions_rad = np.array([glove.positions_at(float(t)) for t in trajectory.times_s])
    return write_session(output, trajectory, (trajectory.times_s, glove.joint_names, positions_rad),
                         time_offset_s=SESSION_START_S, detector=GraspDetector(), overwrite=overwrite)


def same_content(a: Path, b: Path) -> bool:
    """Same topics, times and message values (not bytes: rclpy leaves CDR padding uninitialised)."""
    from rclpy.serialization import deserialize_message

    from virdas_ros.ros.messages import message_type_from_name

    def content(path: Path) -> list:
        return [(m.topic, m.log_time_ns, deserialize_message(m.data, message_type_from_name(m.type_name)))
                for m in BagReader(path).messages()]

    return content(a) == content(b)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=BAGS_DIR, help=f"output directory (default {BAGS_DIR})")
    parser.add_argument("--only", choices=sorted(SESSIONS), action="append", help="make only this session")
    parser.add_argument("--check", action="store_true", help="compare fresh bags with those in --out")
    args = parser.parse_args(argv)
    names = args.only or sorted(SESSIONS)
    if args.check:
        stale = []
        with tempfile.TemporaryDirectory() as scratch:
            for name in names:
                fresh = Path(scratch) / f"{name}.mcap"
                make_session(name, fresh)
                shipped = args.out / f"{name}.mcap"
                if not shipped.exists() or not same_content(fresh, shipped):
                    stale.append(name)
        for name in stale:
            print(f"{args.out / (name + '.mcap')} is missing or out of date; run tools/make_bags.py", file=sys.stderr)
        return 1 if stale else 0
    args.out.mkdir(parents=True, exist_ok=True)
    for name in names:
        path = args.out / f"{name}.mcap"
        count = make_session(name, path)
        print(f"{path}: {count} messages, {path.stat().st_size / 1024:.1f} KiB ({SESSIONS[name].description})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
