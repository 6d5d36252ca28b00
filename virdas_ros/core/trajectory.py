"""Hand trajectories: TUM/CSV files, interpolation, synthetic motions, unit and axis conversion (numpy only)."""

from __future__ import annotations

import math
from decimal import Decimal, InvalidOperation
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import QUATERNION_NORM_TOLERANCE


TIME_COLUMNS_S = ("t", "time", "time_s", "timestamp", "timestamp_s", "stamp", "t_s")
TIME_COLUMNS_NS = ("time_ns", "timestamp_ns", "stamp_ns", "t_ns")
POSITION_COLUMNS = (("x", "y", "z"), ("x_m", "y_m", "z_m"), ("px", "py", "pz"),
                    ("pos_x", "pos_y", "pos_z"), ("tx", "ty", "tz"))
QUATERNION_COLUMNS = (("qx", "qy", "qz", "qw"), ("rot_x", "rot_y", "rot_z", "rot_w"),
                      ("orientation_x", "orientation_y", "orientation_z", "orientation_w"))

POSITION_SCALE_M_PER_UNIT = {"m": 1.0, "cm": 0.01, "mm": 0.001}


# --------------------------------------------------------------------------- quaternions (xyzw)

def quaternion_multiply(a_xyzw: np.ndarray, b_xyzw: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (..., 4) in xyzw order."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a_xyzw, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b_xyzw, dtype=float), -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quaternion_conjugate(q_xyzw: np.ndarray) -> np.ndarray:
    q = np.array(q_xyzw, dtype=float)
    q[..., :3] *= -1.0
    return q


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion xyzw (4,) of a rotation matrix (3, 3), with w >= 0."""
    m = np.asarray(rotation, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    unit = np.array(q)
    unit /= np.linalg.norm(unit)
    return -unit if unit[3] < 0 else unit


def quaternion_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def slerp(q0_xyzw: np.ndarray, q1_xyzw: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions (N, 4) at fractions (N,) in [0, 1]."""
    q0 = np.atleast_2d(np.asarray(q0_xyzw, dtype=float))
    q1 = np.atleast_2d(np.asarray(q1_xyzw, dtype=float)).copy()
    f = np.atleast_1d(np.asarray(fraction, dtype=float))[:, None]
    dot = np.sum(q0 * q1, axis=1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)  # shortest arc
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - f, np.sin((1.0 - f) * theta) / safe)
    w1 = np.where(near, f, np.sin(f * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# --------------------------------------------------------------------------- trajectories

@dataclass(frozen=True)
class Trajectory:
    """A timed pose sequence: times_s (N,) strictly increasing [s], positions_m (N, 3) [m],
    quaternions_xyzw (N, 4) unit, all expressed in the output frame (z up, REP 103)."""

    times_s: np.ndarray
    positions_m: np.ndarray
    quaternions_xyzw: np.ndarray
    times_ns: np.ndarray | None = None  # exact int64 times [ns] when parsed from text, else None

    def __post_init__(self) -> None:
        times_s = np.asarray(self.times_s, dtype=float)
        positions_m = np.asarray(self.positions_m, dtype=float)
        quaternions_xyzw = np.asarray(self.quaternions_xyzw, dtype=float)
        n = times_s.shape[0] if times_s.ndim == 1 else -1
        if n < 1:
            raise InputError(f"trajectory: times_s must be a non-empty (N,) array, got shape {times_s.shape}")
        if positions_m.shape != (n, 3):
            raise InputError(f"trajectory: positions_m must have shape ({n}, 3), got {positions_m.shape}")
        if quaternions_xyzw.shape != (n, 4):
            raise InputError(f"trajectory: quaternions_xyzw must have shape ({n}, 4), got {quaternions_xyzw.shape}")
        for name, values in (("times_s", times_s), ("positions_m", positions_m),
                             ("quaternions_xyzw", quaternions_xyzw)):
            if not np.all(np.isfinite(values)):
                raise InputError(f"trajectory: {name} contains a non-finite value")
        if n > 1 and not np.all(np.diff(times_s) > 0.0):
            index = int(np.argmin(np.diff(times_s) > 0.0)) + 1
            raise InputError(f"trajectory: times_s must be strictly increasing (sample {index})")
        norms = np.linalg.norm(quaternions_xyzw, axis=1)
        if np.any(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE):
            index = int(np.argmax(np.abs(norms - 1.0)))
            raise InputError(f"trajectory: quaternion {index} is not unit (norm {norms[index]:.6g})")
        if self.times_ns is not None:
            times_ns = np.asarray(self.times_ns, dtype=np.int64)
            if times_ns.shape != (n,):
                raise InputError(f"trajectory: times_ns must have shape ({n},), got {times_ns.shape}")
            object.__setattr__(self, "times_ns", times_ns)
        object.__setattr__(self, "times_s", times_s)
        object.__setattr__(self, "positions_m", positions_m)
        object.__setattr__(self, "quaternions_xyzw", quaternions_xyzw / norms[:, None])

    @property
    def start_s(self) -> float:
        return float(self.times_s[0])

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0])

    def __len__(self) -> int:
        return int(self.times_s.shape[0])

    def sample(self, times_s) -> tuple[np.ndarray, np.ndarray]:
        """Positions (M, 3) [m] and quaternions (M, 4) at times (M,) [s]: linear and slerp,
        held constant outside [start, end]."""
        query_s = np.clip(np.atleast_1d(np.asarray(times_s, dtype=float)), self.times_s[0], self.times_s[-1])
        if len(self) == 1:
            m = query_s.shape[0]
            return np.repeat(self.positions_m, m, axis=0), np.repeat(self.quaternions_xyzw, m, axis=0)
        upper = np.clip(np.searchsorted(self.times_s, query_s, side="right"), 1, len(self) - 1)
        lower = upper - 1
        span_s = self.times_s[upper] - self.times_s[lower]
        fraction = np.clip((query_s - self.times_s[lower]) / span_s, 0.0, 1.0)
        positions_m = self.positions_m[lower] + fraction[:, None] * (self.positions_m[upper] - self.positions_m[lower])
        quaternions = slerp(self.quaternions_xyzw[lower], self.quaternions_xyzw[upper], fraction)
        return positions_m, quaternions

    def pose_at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) [m] and quaternion (4,) xyzw at one time [s]."""
        positions_m, quaternions = self.sample([time_s])
        return positions_m[0], quaternions[0]


def _parse_numbers(fields: list[str], path: Path, line_number: int, expected: str) -> list[float]:
    try:
        values = [float(field) for field in fields]
    except ValueError:
        bad = next(f for f in fields if not _is_float(f))
        raise InputError(f"{path}:{line_number}: {bad!r} is not a number; expected {expected}") from None
    for value in values:
        if not math.isfinite(value):
            raise InputError(f"{path}:{line_number}: non-finite value {value!r}; expected {expected}")
    return values


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def parse_time_ns(text: str, scale_to_s: float = 1.0) -> int:
    """A decimal time string as exact integer nanoseconds (floats lose ~0.2 us at epoch seconds)."""
    try:
        value = Decimal(text.strip())
    except InvalidOperation:
        raise ValueError(f"{text!r} is not a number") from None
    nanoseconds = value * Decimal(10) ** 9 if scale_to_s == 1.0 else value * Decimal(repr(scale_to_s * 1e9))
    return int(nanoseconds.to_integral_value())


def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"cannot read {path}: {error}") from None


def _checked_trajectory(rows: list[list[float]], line_numbers: list[int], path: Path,
                        times_ns: list[int] | None = None) -> Trajectory:
    if not rows:
        raise InputError(f"{path}: no samples found")
    data = np.array(rows, dtype=float)
    for i in range(1, len(rows)):
        if data[i, 0] <= data[i - 1, 0]:
            raise InputError(f"{path}:{line_numbers[i]}: time {float(data[i, 0])!r} is not after the previous "
                             f"sample's {float(data[i - 1, 0])!r}; times must strictly increase")
    for i, quaternion in enumerate(data[:, 4:8]):
        norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise InputError(f"{path}:{line_numbers[i]}: quaternion (qx qy qz qw) has norm {norm:.6g}; "
                             "expected a unit quaternion")
    return Trajectory(data[:, 0], data[:, 1:4], data[:, 4:8],
                      None if times_ns is None else np.asarray(times_ns, dtype=np.int64))


def load_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory: ``t x y z qx qy qz qw`` per line, whitespace separated, ``#`` comments."""
    path = Path(path)
    expected = "8 numbers 't x y z qx qy qz qw'"
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    times_ns: list[int] = []
    for line_number, line in enumerate(_read_lines(path), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = text.replace(",", " ").split()
        if len(fields) != 8:
            raise InputError(f"{path}:{line_number}: expected {expected}, got {len(fields)} fields")
        rows.append(_parse_numbers(fields, path, line_number, expected))
        times_ns.append(parse_time_ns(fields[0]))
        line_numbers.append(line_number)
    return _checked_trajectory(rows, line_numbers, path, times_ns)


def read_csv_table(path: str | Path, what: str = "CSV file") -> tuple[list[str], np.ndarray, list[int], list[list[str]]]:
    """Read a numeric CSV with one header line: (column names, values (N, C), line numbers, field texts).

    Blank lines and lines starting with ``#`` are skipped.
    """
    path = Path(path)
    header: list[str] | None = None
    rows: list[list[float]] = []
    texts: list[list[str]] = []
    line_numbers: list[int] = []
    for line_number, line in enumerate(_read_lines(path), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = [field.strip() for field in text.split(",")]
        if header is None:
            if all(_is_float(field) for field in fields):
                raise InputError(f"{path}:{line_number}: {what} needs a header line naming its columns")
            header = fields
            continue
        if len(fields) != len(header):
            raise InputError(f"{path}:{line_number}: expected {len(header)} comma-separated values "
                             f"({', '.join(header)}), got {len(fields)}")
        rows.append(_parse_numbers(fields, path, line_number, f"{len(header)} numbers"))
        texts.append(fields)
        line_numbers.append(line_number)
    if header is None:
        raise InputError(f"{path}: empty {what}")
    values = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return header, values, line_numbers, texts


def time_column(header: list[str], path: Path) -> tuple[int, float]:
    """Index of a CSV's time column (names matched case-insensitively) and its scale to seconds."""
    header = [name.lower() for name in header]
    for names, scale in ((TIME_COLUMNS_S, 1.0), (TIME_COLUMNS_NS, 1e-9)):
        for name in names:
            if name in header:
                return header.index(name), scale
    raise InputError(f"{path}: no time column; expected one of {', '.join(TIME_COLUMNS_S + TIME_COLUMNS_NS)}")


def load_csv(path: str | Path) -> Trajectory:
    """Read a CSV trajectory with a header: a time column (``t`` [s] or ``time_ns``), ``x,y,z`` and
    ``qx,qy,qz,qw`` (or their aliases); other columns are ignored."""
    path = Path(path)
    header, values, line_numbers, texts = read_csv_table(path, "CSV trajectory")
    time_index, time_scale = time_column(header, path)
    header = [name.lower() for name in header]

    def find(groups: tuple[tuple[str, ...], ...], what: str) -> list[int]:
        for group in groups:
            if all(name in header for name in group):
                return [header.index(name) for name in group]
        raise InputError(f"{path}: no {what} columns; expected one of "
                         + "; ".join(",".join(group) for group in groups))

    columns = [time_index] + find(POSITION_COLUMNS, "position") + find(QUATERNION_COLUMNS, "quaternion")
    rows = values[:, columns]
    rows[:, 0] *= time_scale
    times_ns = [parse_time_ns(fields[time_index], time_scale) for fields in texts]
    return _checked_trajectory(rows.tolist(), line_numbers, path, times_ns)


def load_trajectory(path: str | Path) -> Trajectory:
    """Read a ``.csv`` trajectory with a header, anything else as TUM."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"trajectory file {str(path)!r} does not exist")
    return load_csv(path) if path.suffix.lower() == ".csv" else load_tum(path)


def save_tum(path: str | Path, trajectory: Trajectory) -> None:
    lines = ["# t x y z qx qy qz qw"]
    for t, p, q in zip(trajectory.times_s, trajectory.positions_m, trajectory.quaternions_xyzw):
        lines.append(" ".join(f"{v:.9f}" for v in (t, *p, *q)))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def save_csv(path: str | Path, trajectory: Trajectory) -> None:
    lines = ["t,x,y,z,qx,qy,qz,qw"]
    for t, p, q in zip(trajectory.times_s, trajectory.positions_m, trajectory.quaternions_xyzw):
        lines.append(",".join(f"{v:.9f}" for v in (t, *p, *q)))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------- unit and axis conversion

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # +90 deg about x
AXIS_CONVENTIONS = {"z_up": np.eye(3), "y_up": Y_UP_TO_Z_UP}


@dataclass(frozen=True)
class FrameConversion:
    """Maps a device pose to the output frame: ``p_out = R @ (scale * p_src)``, ``q_out = q_R q_src q_R*``.

    ``source2output`` (3, 3) is a proper rotation (``z_up``: identity; ``y_up``: +90 deg
    about x, so the source's y axis becomes z); ``position_scale_m_per_unit`` converts the
    device's unit to metres (0.001 for millimetres).
    """

    position_scale_m_per_unit: float = 1.0
    source2output: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        scale = float(self.position_scale_m_per_unit)
        if not math.isfinite(scale) or scale <= 0.0:
            raise InputError(f"position scale must be finite and > 0 [m per unit], got {scale!r}")
        rotation = np.asarray(self.source2output, dtype=float)
        if rotation.shape != (3, 3) or not np.all(np.isfinite(rotation)):
            raise InputError(f"axis matrix must be a finite (3, 3) array, got shape {rotation.shape}")
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0.0:
            raise InputError("axis matrix must be a proper rotation (orthonormal, det +1); "
                             "a reflection would break right-handedness (REP 103)")
        object.__setattr__(self, "position_scale_m_per_unit", scale)
        object.__setattr__(self, "source2output", rotation)
        object.__setattr__(self, "_q_rotation", matrix_to_quaternion(rotation))

    @classmethod
    def from_names(cls, position_unit: str = "m", axis_convention: str = "z_up",
                   axis_matrix: list[float] | None = None, position_scale: float = 1.0) -> FrameConversion:
        """Build from parameter values: unit ``m|cm|mm`` times an extra scale, and a named axis
        convention (``z_up``, ``y_up``) unless a row-major 9-element ``axis_matrix`` is given."""
        if position_unit not in POSITION_SCALE_M_PER_UNIT:
            raise InputError(f"position unit {position_unit!r} unknown; expected one of "
                             f"{', '.join(POSITION_SCALE_M_PER_UNIT)}")
        rotation: np.ndarray
        if axis_matrix:
            if len(axis_matrix) != 9:
                raise InputError(f"axis_matrix must have 9 values (row-major 3x3), got {len(axis_matrix)}")
            rotation = np.asarray(axis_matrix, dtype=float).reshape(3, 3)
        elif axis_convention in AXIS_CONVENTIONS:
            rotation = AXIS_CONVENTIONS[axis_convention]
        else:
            raise InputError(f"axis convention {axis_convention!r} unknown; expected one of "
                             f"{', '.join(AXIS_CONVENTIONS)}")
        return cls(POSITION_SCALE_M_PER_UNIT[position_unit] * float(position_scale), rotation)

    def apply(self, position_src, quaternion_src_xyzw) -> tuple[np.ndarray, np.ndarray]:
        """Convert one pose or many ((3,), (4,) or (N, 3), (N, 4)); raises InputError if non-finite."""
        position = np.asarray(position_src, dtype=float)
        quaternion = np.asarray(quaternion_src_xyzw, dtype=float)
        if position.shape[-1:] != (3,) or quaternion.shape[-1:] != (4,):
            raise InputError(f"pose must be position (..., 3) and quaternion (..., 4), "
                             f"got {position.shape} and {quaternion.shape}")
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
            raise InputError(f"non-finite pose: position {position.tolist()}, orientation {quaternion.tolist()}")
        norm = np.linalg.norm(quaternion, axis=-1, keepdims=True)
        if np.any(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE):
            raise InputError(f"orientation is not a unit quaternion (norm {np.ravel(norm).tolist()})")
        position_m = (self.position_scale_m_per_unit * position) @ self.source2output.T
        q_rotation = self._q_rotation  # type: ignore[attr-defined]
        quaternion_out = quaternion_multiply(quaternion_multiply(q_rotation, quaternion / norm),
                                             quaternion_conjugate(q_rotation))
        return position_m, quaternion_out


# --------------------------------------------------------------------------- synthetic motions

class Motion(Protocol):
    """A pose source over time: what the tracker driver samples at its rate."""

    @property
    def duration_s(self) -> float: ...

    def pose_at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]: ...


def minimum_jerk(fraction) -> np.ndarray:
    """Minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 of s clipped to [0, 1]: zero velocity and
    acceleration at both ends."""
    s = np.clip(np.asarray(fraction, dtype=float), 0.0, 1.0)
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


IDENTITY_XYZW = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class ApproachInsertMotion:
    """Hover at ``start_m`` until ``move_start_s``, move on a minimum-jerk path to ``end_m`` over
    ``move_duration_s``, then hold until ``duration_s``. Orientation stays ``quaternion_xyzw``.

    Defaults are the peg-in-hole demo: from 0.10 m above the origin straight down along -z to
    0.02 m; the glove's synthetic grasp (1.0 s) and release (5.0 s) bracket the move.
    """

    start_m: tuple[float, float, float] = (0.0, 0.0, 0.10)
    end_m: tuple[float, float, float] = (0.0, 0.0, 0.02)
    move_start_s: float = 1.5
    move_duration_s: float = 3.0
    total_duration_s: float = 6.0
    quaternion_xyzw: tuple[float, float, float, float] = IDENTITY_XYZW

    def __post_init__(self) -> None:
        for name in ("start_m", "end_m"):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise InputError(f"approach_insert: {name} must be 3 finite numbers [m], got {getattr(self, name)!r}")
        if not (self.move_duration_s > 0 and self.move_start_s >= 0
                and self.total_duration_s >= self.move_start_s + self.move_duration_s):
            raise InputError("approach_insert: need move_duration_s > 0, move_start_s >= 0 and "
                             "total_duration_s >= move_start_s + move_duration_s")
        q = np.asarray(self.quaternion_xyzw, dtype=float)
        if q.shape != (4,) or abs(np.linalg.norm(q) - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise InputError(f"approach_insert: quaternion_xyzw must be a unit quaternion, got {self.quaternion_xyzw!r}")

    @property
    def duration_s(self) -> float:
        return float(self.total_duration_s)

    def pose_at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        s = minimum_jerk((time_s - self.move_start_s) / self.move_duration_s)
        start_m = np.asarray(self.start_m, dtype=float)
        position_m = start_m + float(s) * (np.asarray(self.end_m, dtype=float) - start_m)
        q = np.asarray(self.quaternion_xyzw, dtype=float)
        return position_m, q / np.linalg.norm(q)


@dataclass(frozen=True)
class WaypointMotion:
    """Through ``waypoints_m`` (k, 3) in turn: hold ``hold_s`` at each, then a minimum-jerk move
    of ``move_s`` to the next; hold the last until ``total_duration_s``. Orientation fixed.

    Used for pick-and-place sessions: grasp beside the fixture, lift, carry over it, insert.
    """

    waypoints_m: tuple[tuple[float, float, float], ...]
    move_s: tuple[float, ...]
    hold_s: float = 0.5
    start_s: float = 1.0
    total_duration_s: float = 10.0
    quaternion_xyzw: tuple[float, float, float, float] = IDENTITY_XYZW
    yaw_rad: tuple[float, ...] = ()
    """Optional turn of the hand about the scene's z axis at each waypoint [rad], reached with the
    position (a hand that swings a door turns with it); empty: orientation fixed."""

    def __post_init__(self) -> None:
        points = np.asarray(self.waypoints_m, dtype=float)
        if self.yaw_rad and (len(self.yaw_rad) != len(points) or not np.all(np.isfinite(self.yaw_rad))):
            raise InputError(f"waypoints: yaw_rad needs one finite angle per waypoint ({len(points)}), got {self.yaw_rad!r}")
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2 or not np.all(np.isfinite(points)):
            raise InputError(f"waypoints: need at least two finite [x, y, z] points [m], got {self.waypoints_m!r}")
        if len(self.move_s) != len(points) - 1 or not all(m > 0 for m in self.move_s):
            raise InputError(f"waypoints: need one positive move time per segment ({len(points) - 1}), got {self.move_s!r}")
        if self.hold_s < 0 or self.start_s < 0 or self.total_duration_s < self._end_s():
            raise InputError("waypoints: hold_s and start_s must be >= 0 and total_duration_s must cover every move")

    def _end_s(self) -> float:
        return self.start_s + sum(self.move_s) + self.hold_s * (len(self.move_s) - 1)

    @property
    def duration_s(self) -> float:
        return float(self.total_duration_s)

    def pose_at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        points = np.asarray(self.waypoints_m, dtype=float)
        t = time_s - self.start_s
        position_m = points[0]
        yaws = np.asarray(self.yaw_rad, dtype=float) if self.yaw_rad else np.zeros(len(points))
        yaw = yaws[0]
        for index, move_s in enumerate(self.move_s):
            if t <= 0.0:
                break
            s = float(minimum_jerk(t / move_s))
            position_m = points[index] + s * (points[index + 1] - points[index])
            yaw = yaws[index] + s * (yaws[index + 1] - yaws[index])
            t -= move_s + self.hold_s
        q = np.asarray(self.quaternion_xyzw, dtype=float)
        q = q / np.linalg.norm(q)
        if self.yaw_rad:
            q = (Rotation.from_rotvec([0.0, 0.0, yaw]) * Rotation.from_quat(q)).as_quat()
        return np.array(position_m, dtype=float), q


@dataclass(frozen=True)
class CircleMotion:
    """A circle of ``radius_m`` about ``center_m`` in the horizontal plane, one turn per ``period_s``,
    the hand's x axis tangent to the path (yaw follows the motion)."""

    center_m: tuple[float, float, float] = (0.0, 0.0, 0.10)
    radius_m: float = 0.05
    period_s: float = 4.0

    def __post_init__(self) -> None:
        if not (self.radius_m > 0 and self.period_s > 0 and np.all(np.isfinite(self.center_m))):
            raise InputError("circle: need radius_m > 0, period_s > 0 and a finite center_m")

    @property
    def duration_s(self) -> float:
        return float(self.period_s)

    def pose_at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        angle_rad = 2.0 * math.pi * time_s / self.period_s
        position_m = np.asarray(self.center_m, dtype=float) + self.radius_m * np.array(
            [math.cos(angle_rad), math.sin(angle_rad), 0.0])
        yaw_rad = angle_rad + math.pi / 2.0
        return position_m, np.array([0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0)])


@dataclass(frozen=True)
class TrajectoryMotion:
    """A loaded trajectory as a Motion whose time starts at 0 (file times are offset by their first)."""

    trajectory: Trajectory

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s

    def pose_at(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        return self.trajectory.pose_at(self.trajectory.start_s + time_s)


SYNTHETIC_MOTIONS = {"approach_insert": ApproachInsertMotion, "circle": CircleMotion}


def sample_motion(motion: Motion, rate_hz: float, duration_s: float | None = None) -> Trajectory:
    """Sample a motion at ``rate_hz`` from 0 to its duration (or ``duration_s``) inclusive."""
    if not (rate_hz > 0 and math.isfinite(rate_hz)):
        raise InputError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
    total_s = motion.duration_s if duration_s is None else float(duration_s)
    count = int(math.floor(total_s * rate_hz + 1e-9)) + 1
    times_s = np.arange(count) / rate_hz
    poses = [motion.pose_at(float(t)) for t in times_s]
    return Trajectory(times_s, np.array([p for p, _ in poses]), np.array([q for _, q in poses]))


def motion_time_s(elapsed_s: float, duration_s: float, loop: bool) -> float:
    """Time within a motion after ``elapsed_s``: wrapped when looping, else clamped at the end."""
    if elapsed_s < 0.0:
        return 0.0
    if loop and duration_s > 0.0:
        return math.fmod(elapsed_s, duration_s)
    return min(elapsed_s, duration_s)


def recorded_time_s(first_s: float, elapsed_s: float, duration_s: float, loop: bool) -> float:
    """The recorded time of the sample a recording plays ``elapsed_s`` after its start: its first
    time ``first_s``, plus the laps done when looping, plus :func:`motion_time_s`."""
    laps = math.floor(elapsed_s / duration_s) if (loop and duration_s > 0) else 0
    return first_s + laps * duration_s + motion_time_s(elapsed_s, duration_s, loop)
