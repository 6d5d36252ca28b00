"""The physics state on disk, so that a physics process killed mid-session resumes where it was.

A checkpoint holds what the engine cannot get back from the other nodes: every part's COM pose
and velocities, the joints it has realized, and the time. Hand wrenches are not kept (the
stiffness controller streams them) and neither are contacts (PyBullet finds them again).

The file is JSON, written to a temporary file beside it and renamed over it, so a process
killed while writing leaves the previous checkpoint whole. ``read_checkpoint`` accepts a file
only for the scene file it was written for (its SHA-256), and says in one line why not.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from virdas_ros.core.errors import VirdasError
from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.interface import EngineState, PhysicsEngine

FORMAT = "virdas-physics-checkpoint/1"


class CheckpointError(VirdasError):
    """A checkpoint that cannot be used here (missing, damaged, another scene); the message says which."""


@dataclass(frozen=True)
class Checkpoint:
    """Engine state and joints at engine time ``state.time_s``; ``time_origin_s`` is the scene time of
    engine time 0, ``written_wall_s`` the wall-clock time (``time.time()``) when it was taken."""

    scene_sha256: str
    state: EngineState
    joints: tuple[JointDef, ...]
    time_origin_s: float
    written_wall_s: float


def scene_digest(scene_path: str | os.PathLike) -> str:
    """SHA-256 of the scene file's bytes: a checkpoint is only valid for the exact file it came from."""
    return hashlib.sha256(Path(scene_path).read_bytes()).hexdigest()


def _plain(value):
    """A JointDef field as JSON: arrays as nested lists, None as null, a range as [lower, upper] with an
    unbounded side as "inf"/"-inf" (JSON has no inf; ``float()`` reads the strings back)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [float(v) if math.isfinite(v) else repr(float(v)) for v in value]
    return value


def _joint_to_dict(joint: JointDef) -> dict:
    return {field.name: _plain(getattr(joint, field.name)) for field in fields(JointDef)}


def _joint_from_dict(data: dict) -> JointDef:
    ranges = ("translation_range_m", "rotation_range_rad")
    values: dict[str, Any] = {}  # JointDef's fields by name, of the types its fields have
    for field in fields(JointDef):
        value = data.get(field.name)
        if value is not None and field.name in ranges:
            value = (float(value[0]), float(value[1]))
        elif isinstance(value, list):
            value = np.asarray(value, dtype=float)
        values[field.name] = value
    return JointDef(**values)


def write_checkpoint(path: str | os.PathLike, checkpoint: Checkpoint) -> None:
    """Write atomically: a temporary file in the same directory, renamed over ``path``."""
    path = Path(path)
    state = checkpoint.state
    document = {
        "format": FORMAT,
        "scene_sha256": checkpoint.scene_sha256,
        "time_origin_s": checkpoint.time_origin_s,
        "written_wall_s": checkpoint.written_wall_s,
        "time_s": state.time_s,
        "parts": [{"name": name, "position_m": state.positions_m[i].tolist(),
                   "quaternion_xyzw": state.quaternions_xyzw[i].tolist(), "linear_m_s": state.linear_m_s[i].tolist(),
                   "angular_rad_s": state.angular_rad_s[i].tolist()} for i, name in enumerate(state.names)],
        "joints": [_joint_to_dict(joint) for joint in checkpoint.joints],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            json.dump(document, file, allow_nan=False)
            # No fsync: the fault is a killed process, whose written pages the kernel keeps; an
            # fsync at 10 Hz would stall the physics loop on a slow disk.
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def read_checkpoint(path: str | os.PathLike, scene_sha256: str) -> Checkpoint:
    """The checkpoint at ``path`` if it was written for the scene with ``scene_sha256``; else CheckpointError."""
    path = Path(path)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path}: unreadable checkpoint ({error})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a {FORMAT} file")
    if document.get("scene_sha256") != scene_sha256:
        raise CheckpointError(f"{path}: written for another scene file (or the scene file changed since)")
    try:
        parts = document["parts"]
        state = EngineState(
            float(document["time_s"]), tuple(str(p["name"]) for p in parts),
            np.array([p["position_m"] for p in parts], dtype=float).reshape(len(parts), 3),
            np.array([p["quaternion_xyzw"] for p in parts], dtype=float).reshape(len(parts), 4),
            np.array([p["linear_m_s"] for p in parts], dtype=float).reshape(len(parts), 3),
            np.array([p["angular_rad_s"] for p in parts], dtype=float).reshape(len(parts), 3))
        joints = tuple(_joint_from_dict(j) for j in document["joints"])
        checkpoint = Checkpoint(scene_sha256, state, joints, float(document["time_origin_s"]),
                                float(document["written_wall_s"]))
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise CheckpointError(f"{path}: damaged checkpoint ({type(error).__name__}: {error})") from None
    numbers = (state.time_s, checkpoint.time_origin_s, checkpoint.written_wall_s)
    arrays = (state.positions_m, state.quaternions_xyzw, state.linear_m_s, state.angular_rad_s)
    if not (all(math.isfinite(v) for v in numbers) and all(np.all(np.isfinite(a)) for a in arrays)):
        raise CheckpointError(f"{path}: damaged checkpoint (non-finite values)")
    return checkpoint



@dataclass(frozen=True)
class Resumption:
    """What came of resuming from a checkpoint file: ``checkpoint`` and its ``age_s`` [s] when the engine
    now holds its state (None: it starts from the scene); ``found``: there was a file; ``note`` says which."""

    checkpoint: Checkpoint | None
    age_s: float
    found: bool
    note: str


def read_fresh_checkpoint(path: str | os.PathLike, scene_sha256: str, max_age_s: float,
                          now_wall_s: float) -> tuple[Checkpoint, float]:
    """``read_checkpoint``, refused (CheckpointError) when it is older than ``max_age_s`` [s] at the wall-clock
    time ``now_wall_s`` [s, ``time.time()``]; with its age [s]."""
    checkpoint = read_checkpoint(path, scene_sha256)
    age_s = max(0.0, now_wall_s - checkpoint.written_wall_s)
    if age_s > max_age_s:
        raise CheckpointError(f"{path}: {age_s:.1f} s old, more than checkpoint_max_age_s {max_age_s:g} s")
    return checkpoint, age_s


def restore_checkpoint(engine: PhysicsEngine, checkpoint: Checkpoint) -> None:
    """Put the checkpoint's state and joints in ``engine``, or nothing: on a VirdasError (e.g. the scene's
    parts differ) the engine is put back as it was and the error raised."""
    initial_state, initial_joints = engine.get_state(), tuple(engine.joints.values())
    try:
        engine.set_state(checkpoint.state)
        engine.set_joints(checkpoint.joints)
    except VirdasError:
        engine.set_state(initial_state)
        engine.set_joints(initial_joints)
        raise


def resume_engine(engine: PhysicsEngine, path: str | os.PathLike, scene_sha256: str, max_age_s: float,
                  now_wall_s: float) -> Resumption:
    """Restore the checkpoint at ``path`` into ``engine`` if there is a usable one (written for the scene
    with ``scene_sha256``, at most ``max_age_s`` [s] before the wall-clock time ``now_wall_s``)."""
    if not Path(path).exists():
        return Resumption(None, math.nan, False, f"no checkpoint at {path}: starting from the scene")
    try:
        checkpoint, age_s = read_fresh_checkpoint(path, scene_sha256, max_age_s, now_wall_s)
    except VirdasError as error:
        return Resumption(None, math.nan, True, f"not resuming: {error}; starting from the scene")
    try:
        restore_checkpoint(engine, checkpoint)
    except VirdasError as error:  # e.g. the scene's parts differ: back to the scene as it was
        return Resumption(None, math.nan, True, f"not resuming from {path}: {error}; starting from the scene")
    return Resumption(checkpoint, age_s, True,
                      f"resumed from checkpoint {path} ({age_s:.2f} s old): engine time {checkpoint.state.time_s:.3f} s, "
                      f"joints {sorted(j.name for j in checkpoint.joints)}")


class Checkpointer:
    """A physics process's checkpoint file ``path`` for the scene file ``scene_path``: resumed from when the
    process starts, written every ``period_s`` of wall time."""

    def __init__(self, path: str | os.PathLike, scene_path: str | os.PathLike, period_s: float) -> None:
        self.path, self.period_s = path, period_s
        self.scene_sha256 = scene_digest(scene_path)
        self.last_write_monotonic_s = -math.inf  # of the last write, or attempt

    def resume(self, engine: PhysicsEngine, max_age_s: float, now_wall_s: float) -> Resumption:
        """``resume_engine`` from this file (``now_wall_s``: ``time.time()``)."""
        return resume_engine(engine, self.path, self.scene_sha256, max_age_s, now_wall_s)

    def write_due(self, engine: PhysicsEngine, time_origin_s: float, monotonic_s: float, now_wall_s: float) -> bool:
        """Write the engine's state and joints if ``period_s`` has passed since the last write (or attempt);
        True if it wrote. OSError, or ValueError for a non-finite state (JSON cannot hold it), when the
        write fails: the next attempt is a period later."""
        if monotonic_s - self.last_write_monotonic_s < self.period_s:
            return False
        self.last_write_monotonic_s = monotonic_s
        write_checkpoint(self.path, Checkpoint(self.scene_sha256, engine.get_state(), tuple(engine.joints.values()),
                                               time_origin_s, now_wall_s))
        return True
