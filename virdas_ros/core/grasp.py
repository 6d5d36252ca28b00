"""Grasp detection from finger flexion with hysteresis, glove unit handling and a synthetic glove (numpy only)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.trajectory import parse_time_ns, read_csv_table, time_column

# Default joints of the synthetic glove: two flexion joints per finger [rad].
DEFAULT_JOINT_NAMES = (
    "thumb_mcp", "thumb_ip", "index_mcp", "index_pip", "middle_mcp", "middle_pip",
    "ring_mcp", "ring_pip", "pinky_mcp", "pinky_pip",
)
JOINT_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}


def joint_positions_to_rad(values, unit: str) -> np.ndarray:
    """Joint positions (N,) or (M, N) in ``unit`` (``rad`` or ``deg``) as radians."""
    if unit not in JOINT_UNITS:
        raise InputError(f"joint unit {unit!r} unknown; expected one of {', '.join(JOINT_UNITS)}")
    return np.asarray(values, dtype=float) * JOINT_UNITS[unit]


@dataclass
class GraspDetector:
    """Grasp state from the mean flexion of chosen joints, with hysteresis.

    A grasp starts when the mean flexion reaches ``close_threshold_rad`` and ends when it
    falls to ``open_threshold_rad``; in between the state is kept, so noise around one
    threshold does not make the grasp chatter. ``flexion_joints`` names the joints that
    count (empty: all of them).
    """

    close_threshold_rad: float = 1.0
    open_threshold_rad: float = 0.6
    flexion_joints: tuple[str, ...] = ()
    grasping: bool = False

    def __post_init__(self) -> None:
        close, open_ = float(self.close_threshold_rad), float(self.open_threshold_rad)
        if not (math.isfinite(close) and math.isfinite(open_)):
            raise InputError(f"grasp thresholds must be finite, got close {close!r} and open {open_!r} [rad]")
        if not close > open_:
            raise InputError(f"close_threshold_rad ({close}) must be greater than open_threshold_rad "
                             f"({open_}) for hysteresis")
        self.close_threshold_rad, self.open_threshold_rad = close, open_
        self.flexion_joints = tuple(self.flexion_joints)

    def flexion_rad(self, joint_names: list[str] | tuple[str, ...], positions_rad) -> float:
        """Mean flexion [rad] of the chosen joints among ``joint_names`` with ``positions_rad``."""
        positions = np.asarray(positions_rad, dtype=float)
        if positions.ndim != 1 or positions.shape[0] != len(joint_names):
            raise InputError(f"joint positions must have shape ({len(joint_names)},) to match the names, "
                             f"got {positions.shape}")
        if self.flexion_joints:
            missing = [name for name in self.flexion_joints if name not in joint_names]
            if missing:
                raise InputError(f"flexion joints {missing} are not among the glove's joints {list(joint_names)}")
            positions = positions[[list(joint_names).index(name) for name in self.flexion_joints]]
        if positions.size == 0:
            raise InputError("no joint positions to compute flexion from")
        if not np.all(np.isfinite(positions)):
            raise InputError(f"non-finite joint position in {positions.tolist()}")
        return float(np.mean(positions))

    def update(self, flexion_rad: float) -> bool:
        """Feed one flexion value [rad]; returns the (possibly changed) grasp state."""
        if not math.isfinite(flexion_rad):
            raise InputError(f"flexion must be finite, got {flexion_rad!r}")
        if not self.grasping and flexion_rad >= self.close_threshold_rad:
            self.grasping = True
        elif self.grasping and flexion_rad <= self.open_threshold_rad:
            self.grasping = False
        return self.grasping


def smoothstep(fraction) -> np.ndarray:
    s = np.clip(np.asarray(fraction, dtype=float), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


@dataclass(frozen=True)
class SyntheticGlove:
    """Open hand, closing around ``grasp_time_s`` and opening around ``release_time_s``.

    Each transition is a smoothstep of ``transition_s`` centred on its time, from
    ``open_rad`` to ``closed_rad`` on every joint, so the mean flexion crosses a threshold
    halfway between the two at the stated time.
    """

    grasp_time_s: float = 1.0
    release_time_s: float = 5.0
    joint_names: tuple[str, ...] = DEFAULT_JOINT_NAMES
    open_rad: float = 0.1
    closed_rad: float = 1.4
    transition_s: float = 0.3
    total_duration_s: float = 6.0

    def __post_init__(self) -> None:
        if not self.joint_names:
            raise InputError("synthetic glove: joint_names must not be empty")
        if not (0.0 <= self.grasp_time_s < self.release_time_s):
            raise InputError(f"synthetic glove: need 0 <= grasp time ({self.grasp_time_s}) < "
                             f"release time ({self.release_time_s}) [s]")
        if not self.transition_s > 0.0:
            raise InputError(f"synthetic glove: transition_s must be > 0, got {self.transition_s}")
        if not self.total_duration_s >= self.release_time_s:
            raise InputError("synthetic glove: total_duration_s must not end before the release")

    @property
    def duration_s(self) -> float:
        return float(self.total_duration_s)

    def positions_at(self, time_s: float) -> np.ndarray:
        """Joint positions (len(joint_names),) [rad] at ``time_s``."""
        half_s = self.transition_s / 2.0
        closing = float(smoothstep((time_s - self.grasp_time_s + half_s) / self.transition_s))
        opening = float(smoothstep((time_s - self.release_time_s + half_s) / self.transition_s))
        flexion = self.open_rad + (self.closed_rad - self.open_rad) * (closing - opening)
        return np.full(len(self.joint_names), flexion)


@dataclass(frozen=True)
class GloveRecording:
    """Joint positions over time from a file: times_s (N,), positions_rad (N, J), joint_names (J)."""

    times_s: np.ndarray
    positions_rad: np.ndarray
    joint_names: tuple[str, ...]
    times_ns: np.ndarray | None = None  # exact int64 times [ns] from the file's text

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0])

    def positions_at(self, time_s: float) -> np.ndarray:
        """Linearly interpolated positions [rad] at ``time_s`` after the first sample."""
        query_s = self.times_s[0] + time_s
        return np.array([np.interp(query_s, self.times_s, column) for column in self.positions_rad.T])


def load_glove_csv(path: str | Path, unit: str = "rad") -> GloveRecording:
    """Read a glove CSV: a header with a time column (``t`` [s] or ``time_ns``) and one column per joint."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"glove file {str(path)!r} does not exist")
    header, values, line_numbers, texts = read_csv_table(path, "glove CSV")
    time_index, time_scale = time_column(header, path)
    joint_indices = [i for i in range(len(header)) if i != time_index]
    if not joint_indices:
        raise InputError(f"{path}: no joint columns besides the time column")
    if values.shape[0] == 0:
        raise InputError(f"{path}: no samples found")
    times_s = values[:, time_index] * time_scale
    for i in range(1, len(times_s)):
        if times_s[i] <= times_s[i - 1]:
            raise InputError(f"{path}:{line_numbers[i]}: time {float(times_s[i])!r} is not after the previous "
                             f"sample's {float(times_s[i - 1])!r}; times must strictly increase")
    times_ns = np.array([parse_time_ns(fields[time_index], time_scale) for fields in texts], dtype=np.int64)
    return GloveRecording(times_s, joint_positions_to_rad(values[:, joint_indices], unit),
                          tuple(header[i] for i in joint_indices), times_ns)
