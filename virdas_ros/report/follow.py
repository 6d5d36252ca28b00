"""How closely a held part follows the hand: displacement error and lag from a session's stamps (pure numpy).

The hand's displacement since the grasp is what the spring asks of the part's centre of mass; the
part's displacement since the grasp is what it did. Both are read on the session's own clock (the
header stamps), so a replay on simulated time is judged on the time the physics saw.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class FollowMetrics:
    """Error of the part's displacement against the hand's over ``duration_s`` of holding in free space.

    ``rms_m``/``max_m``: the error at equal stamps [m]; ``lag_s``: the delay of the hand's displacement
    that fits the part's best (0 to ``max_lag_s`` on a 5 ms grid); ``rms_at_lag_m``: the error at that delay.
    """

    samples: int
    duration_s: float
    rms_m: float
    max_m: float
    lag_s: float
    rms_at_lag_m: float


def follow_metrics(hand_time_s: np.ndarray, hand_position_m: np.ndarray, part_time_s: np.ndarray,
                   part_com_m: np.ndarray, start_s: float, end_s: float, max_lag_s: float = 0.5,
                   lag_step_s: float = 0.005) -> FollowMetrics:
    """Compare the displacements since ``start_s`` (the grasp) over [start_s, end_s].

    ``hand_time_s`` (n,), ``hand_position_m`` (n, 3): hand poses; ``part_time_s`` (m,), ``part_com_m`` (m, 3):
    the part's centre of mass. Hand positions are interpolated at the part's stamps.
    """
    hand_time_s = np.asarray(hand_time_s, dtype=float)
    part_time_s = np.asarray(part_time_s, dtype=float)
    hand_position_m = np.asarray(hand_position_m, dtype=float).reshape(-1, 3)
    part_com_m = np.asarray(part_com_m, dtype=float).reshape(-1, 3)
    inside = (part_time_s >= start_s) & (part_time_s <= end_s)
    if np.count_nonzero(inside) < 2 or hand_time_s.size < 2:
        return FollowMetrics(int(np.count_nonzero(inside)), 0.0, np.nan, np.nan, np.nan, np.nan)
    times_s = part_time_s[inside]

    def hand_at(t_s: np.ndarray) -> np.ndarray:
        return np.stack([np.interp(t_s, hand_time_s, hand_position_m[:, axis]) for axis in range(3)], axis=1)

    part_displacement_m = part_com_m[inside] - part_com_m[inside][0]

    def error_m(lag_s: float) -> np.ndarray:
        hand_m = hand_at(times_s - lag_s)
        return np.linalg.norm(part_displacement_m - (hand_m - hand_m[0]), axis=1)

    errors_m = error_m(0.0)
    lags_s = np.arange(0.0, max_lag_s + 1e-12, lag_step_s)
    rms_by_lag_m = np.array([np.sqrt(np.mean(error_m(float(lag)) ** 2)) for lag in lags_s])
    best = int(np.argmin(rms_by_lag_m))
    return FollowMetrics(samples=int(times_s.size), duration_s=float(times_s[-1] - times_s[0]),
                         rms_m=float(np.sqrt(np.mean(errors_m ** 2))), max_m=float(errors_m.max()),
                         lag_s=float(lags_s[best]), rms_at_lag_m=float(rms_by_lag_m[best]))


@dataclass(frozen=True)
class FollowSeries:
    """What :func:`follow_metrics` needs from a recording, on its header stamps [s]: the hand's poses
    (sorted by stamp), one part's centre of mass, and the events as (stamp, kind) pairs."""

    hand_time_s: np.ndarray
    hand_position_m: np.ndarray
    part_time_s: np.ndarray
    part_com_m: np.ndarray
    events: list[tuple[float, int]]


def read_follow_series(path, part: str) -> FollowSeries:
    """Read hand poses, ``part``'s states and the events of a session recording with rosbags (an
    independent reader: the message definitions stored in the file, not the project's)."""
    from rosbags.highlevel import AnyReader

    hand_t, hand_p, part_t, part_com, events = [], [], [], [], []
    with AnyReader([Path(path)]) as reader:
        wanted = [c for c in reader.connections if c.topic in ("/hand/pose", "/parts/states", "/assembly/events")]
        for connection, _, raw in reader.messages(connections=wanted):
            message: Any = reader.deserialize(raw, connection.msgtype)  # of the type stored in the file
            t_s = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
            if connection.topic == "/hand/pose":
                hand_t.append(t_s)
                hand_p.append((message.pose.position.x, message.pose.position.y, message.pose.position.z))
            elif connection.topic == "/parts/states":
                for state in message.parts:
                    if state.name == part:
                        part_t.append(t_s)
                        part_com.append((state.com.x, state.com.y, state.com.z))
            else:
                events.append((t_s, int(message.kind)))
    order = np.argsort(hand_t)
    return FollowSeries(np.array(hand_t)[order], np.array(hand_p).reshape(-1, 3)[order], np.array(part_t),
                        np.array(part_com).reshape(-1, 3), events)
