"""Read a recorded assembly session (MCAP, ros2 profile) into arrays, independently of rclpy.

Decoding uses the ``ros2msg`` schemas stored in the file (mcap-ros2-support), so a session
can be read on a machine where the message packages are not installed.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from virdas_ros.core.errors import BagError
from virdas_ros.ros.names import (
    ASSEMBLY_EVENTS, CLOCK, EVENT_KIND_NAMES, HAND_POSE, HAND_WRENCH, JOINT_SPECS, PART_STATES, STIFFNESS_STATE,
)


@dataclass
class Event:
    time_s: float
    kind: str
    source: str
    parts: list[str]
    constraints: list[str]
    joint_type: str
    value: float
    message: str


@dataclass
class StiffnessSeries:
    """Stiffness-controller state over time for one part; arrays of shape (n,)."""

    time_s: np.ndarray
    force_stiffness_n_per_m: np.ndarray
    torque_stiffness_nm_per_rad: np.ndarray
    displacement_ratio: np.ndarray
    force_n: np.ndarray
    band: np.ndarray
    constrained: np.ndarray
    clamp_active: np.ndarray


@dataclass
class SessionData:
    """A session as arrays. Times are seconds from the first message's log time."""

    path: Path
    start_ns: int
    duration_s: float
    topic_counts: dict[str, int]
    events: list[Event] = field(default_factory=list)
    stiffness: dict[str, StiffnessSeries] = field(default_factory=dict)
    part_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    part_stamp_s: np.ndarray = field(default_factory=lambda: np.zeros(0))         # header stamps [s], the physics' clock
    part_positions_m: dict[str, np.ndarray] = field(default_factory=dict)      # (n, 3)
    part_quaternions_xyzw: dict[str, np.ndarray] = field(default_factory=dict)  # (n, 4)
    joint_timeline: list[tuple[float, list[tuple[str, str]]]] = field(default_factory=list)
    hand_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hand_positions_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    wrench_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wrench_force_norm_n: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def clock(self) -> str:
        """The clock the session ran on: simulated when the recording holds /clock, else the wall clock."""
        return "simulated (/clock)" if self.topic_counts.get(CLOCK, 0) else "wall clock"

    @property
    def real_time_factor(self) -> float:
        """Simulated time of the /parts/states stamps over their log-time span [s/s], up to the first
        stamp that goes back (a restarted physics); NaN with fewer than two."""
        back = np.flatnonzero(np.diff(self.part_stamp_s) < 0)
        end = int(back[0]) + 1 if back.size else self.part_stamp_s.size
        if end < 2 or self.part_time_s[end - 1] <= self.part_time_s[0]:
            return float("nan")
        return float((self.part_stamp_s[end - 1] - self.part_stamp_s[0]) / (self.part_time_s[end - 1] - self.part_time_s[0]))

    def pose_at(self, time_s: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Each part's (position (3,), quaternion (4,)) at the last state at or before ``time_s``."""
        if self.part_time_s.size == 0:
            return {}
        index = int(np.clip(np.searchsorted(self.part_time_s, time_s, side="right") - 1, 0, self.part_time_s.size - 1))
        return {name: (self.part_positions_m[name][index], self.part_quaternions_xyzw[name][index])
                for name in self.part_positions_m}


def read_session(path: str | Path) -> SessionData:
    """Read the topics a session report needs; BagError if the file is not a readable MCAP."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path)
    if not path.is_file():
        raise BagError(f"{path}: no such recording")
    counts: dict[str, int] = defaultdict(int)
    events: list[Event] = []
    stiffness_rows: dict[str, list[tuple]] = defaultdict(list)
    part_rows: list[tuple[int, dict[str, tuple]]] = []
    part_stamps: list[float] = []
    joints: list[tuple[int, list[tuple[str, str]]]] = []
    hand_rows: list[tuple[int, tuple]] = []
    wrench_rows: list[tuple[int, float]] = []
    start_ns = None
    end_ns = 0
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed below
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, record, message in reader.iter_decoded_messages(log_time_order=True):
            topic = channel.topic
            t_ns = record.log_time
            start_ns = t_ns if start_ns is None else min(start_ns, t_ns)
            end_ns = max(end_ns, t_ns)
            counts[topic] += 1
            if topic == ASSEMBLY_EVENTS:
                events.append(Event(t_ns, EVENT_KIND_NAMES.get(message.kind, str(message.kind)), message.source,
                                    list(message.parts), list(message.constraints), message.joint_type,
                                    float(message.value), message.message))
            elif topic == STIFFNESS_STATE and message.grasped:
                stiffness_rows[message.part].append((
                    t_ns, message.force_stiffness_n_per_m, message.torque_stiffness_nm_per_rad,
                    message.displacement_ratio, message.force_n, message.band, message.constrained,
                    message.clamp_active))
            elif topic == PART_STATES:
                part_stamps.append(message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec)
                part_rows.append((t_ns, {p.name: ((p.pose.position.x, p.pose.position.y, p.pose.position.z),
                                                  (p.pose.orientation.x, p.pose.orientation.y,
                                                   p.pose.orientation.z, p.pose.orientation.w))
                                         for p in message.parts}))
            elif topic == JOINT_SPECS:
                joints.append((t_ns, [(j.name, j.type) for j in message.joints]))
            elif topic == HAND_POSE:
                p = message.pose.position
                hand_rows.append((t_ns, (p.x, p.y, p.z)))
            elif topic == HAND_WRENCH:
                f = message.wrench.force
                wrench_rows.append((t_ns, float(np.linalg.norm([f.x, f.y, f.z]))))
    except (McapError, ValueError, KeyError, EOFError, OSError) as error:
        raise BagError(f"{path}: cannot read the recording: {error}") from None
    finally:
        if "stream" in locals():
            stream.close()
    if start_ns is None:
        raise BagError(f"{path}: the recording holds no messages")

    def seconds(t_ns: float) -> float:  # an event holds its log time [ns] until made session time here
        return (t_ns - start_ns) * 1e-9

    session = SessionData(path, start_ns, seconds(end_ns), dict(counts))
    for event in events:
        event.time_s = seconds(event.time_s)
    session.events = events
    for part, rows in stiffness_rows.items():
        columns = list(zip(*rows))
        force_k, torque_k, ratio, force = (np.array(c, dtype=float) for c in columns[1:5])
        session.stiffness[part] = StiffnessSeries(
            np.array([seconds(t) for t in columns[0]]), force_k, torque_k, ratio, force,
            np.array(columns[5], dtype=int), np.array(columns[6], dtype=bool), np.array(columns[7], dtype=bool))
    if part_rows:
        names = sorted({name for _, parts in part_rows for name in parts})
        session.part_time_s = np.array([seconds(t) for t, _ in part_rows])
        session.part_stamp_s = np.array(part_stamps)
        for name in names:
            last = ((np.nan,) * 3, (0.0, 0.0, 0.0, 1.0))
            positions, quaternions = [], []
            for _, parts in part_rows:
                last = parts.get(name, last)
                positions.append(last[0])
                quaternions.append(last[1])
            session.part_positions_m[name] = np.array(positions, dtype=float)
            session.part_quaternions_xyzw[name] = np.array(quaternions, dtype=float)
    session.joint_timeline = [(seconds(t), j) for t, j in joints]
    if hand_rows:
        session.hand_time_s = np.array([seconds(t) for t, _ in hand_rows])
        session.hand_positions_m = np.array([p for _, p in hand_rows], dtype=float)
    if wrench_rows:
        session.wrench_time_s = np.array([seconds(t) for t, _ in wrench_rows])
        session.wrench_force_norm_n = np.array([f for _, f in wrench_rows])
    return session
