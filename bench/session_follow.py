"""How well a recorded session kept time and how closely the held part followed the hand, read with rosbags.

An independent reader (rosbags, not the project's own): from a session recording (``virdas run
... --record s.mcap``) it gives

- the real-time factor: simulated time of the ``/parts/states`` stamps over the wall time of
  their log times (the recorder's clock), up to the first stamp that goes back;
- for the part held longest (``/assembly/events`` grasped ... ungrasped): the RMS and the largest
  distance between its centre-of-mass displacement and the hand's displacement since the grasp,
  both on the recorder's clock, and the lag: the delay of the hand's displacement that fits the
  part's best (searched from 0 to 2 s in 5 ms steps).

Run: ``.venv/bin/python bench/session_follow.py s.mcap [--json]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

GRASPED, UNGRASPED = 8, 9  # AssemblyEvent.KIND_GRASPED, KIND_UNGRASPED


def read(path: Path) -> dict:
    store = get_typestore(Stores.ROS2_JAZZY)
    hand, parts, events = [], [], []
    with Reader(path) as reader:
        for connection in reader.connections:
            if connection.msgtype not in store.types:
                store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        wanted = [c for c in reader.connections if c.topic in ("/hand/pose", "/parts/states", "/assembly/events")]
        for connection, log_ns, raw in reader.messages(connections=wanted):
            message = store.deserialize_cdr(raw, connection.msgtype)
            t_s = log_ns * 1e-9
            if connection.topic == "/hand/pose":
                p = message.pose.position
                hand.append((t_s, p.x, p.y, p.z))
            elif connection.topic == "/parts/states":
                stamp_s = message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec
                parts.append((t_s, stamp_s, {s.name: (s.com.x, s.com.y, s.com.z) for s in message.parts}))
            else:
                events.append((t_s, message.kind, list(message.parts)))
    return {"hand": hand, "parts": parts, "events": events}


def held_interval(events: list, end_s: float) -> tuple[str, float, float] | None:
    """The longest grasp: (part, grasp time, release time) on the recorder's clock."""
    best, open_grasp = None, None
    for t_s, kind, parts in sorted(events):
        if kind == GRASPED and parts:
            open_grasp = (parts[0], t_s)
        elif kind == UNGRASPED and open_grasp is not None:
            if best is None or t_s - open_grasp[1] > best[2] - best[1]:
                best = (open_grasp[0], open_grasp[1], t_s)
            open_grasp = None
    if open_grasp is not None and (best is None or end_s - open_grasp[1] > best[2] - best[1]):
        best = (open_grasp[0], open_grasp[1], end_s)
    return best


def follow(path: Path) -> dict:
    data = read(path)
    parts = data["parts"]
    log_s = np.array([p[0] for p in parts])
    stamp_s = np.array([p[1] for p in parts])
    # up to the first stamp that goes back (a node restarted, or one last state at shutdown on another clock)
    back = np.flatnonzero(np.diff(stamp_s) < 0)
    end = int(back[0]) + 1 if back.size else len(parts)
    result = {"recording": str(path), "part_states": len(parts), "stamps_going_back": int(back.size),
              "real_time_factor": float((stamp_s[end - 1] - stamp_s[0]) / (log_s[end - 1] - log_s[0])) if end > 1 else None}
    interval = held_interval(data["events"], log_s[-1] if len(parts) else 0.0)
    hand = np.array(data["hand"])
    if interval is None or hand.size == 0:
        return result
    name, start_s, end_s = interval
    inside = (log_s >= start_s) & (log_s <= end_s) & np.array([name in p[2] for p in parts])
    t_part = log_s[inside]
    com = np.array([parts[i][2][name] for i in np.flatnonzero(inside)])
    if len(t_part) < 2:
        return result
    t_hand, xyz_hand = hand[:, 0], hand[:, 1:]

    def hand_at(times):
        return np.stack([np.interp(times, t_hand, xyz_hand[:, a]) for a in range(3)], axis=1)

    part_displacement = com - com[0]

    def error(delay_s):
        h = hand_at(t_part - delay_s)
        return np.linalg.norm(part_displacement - (h - hand_at(np.array([t_part[0] - delay_s]))), axis=1)

    delays = np.arange(0.0, 2.0 + 1e-9, 0.005)
    rms = [float(np.sqrt(np.mean(error(d) ** 2))) for d in delays]
    now = error(0.0)
    result.update({"held_part": name, "held_s": float(end_s - start_s), "rms_mm": 1e3 * float(np.sqrt(np.mean(now ** 2))),
                   "max_mm": 1e3 * float(now.max()), "lag_s": float(delays[int(np.argmin(rms))]),
                   "rms_at_lag_mm": 1e3 * min(rms)})
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("--json", action="store_true", help="print JSON instead of one line")
    args = parser.parse_args(argv)
    result = follow(args.recording)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in result.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
