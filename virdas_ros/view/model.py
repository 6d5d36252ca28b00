"""Plain-data state of the live view: newest-message slots, the event list, panel text, glyph geometry,
the virtual hand (no rclpy, no viser)."""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import authored_quaternion
from virdas_ros.ros.names import EVENT_KIND_NAMES

# virdas_msgs/StiffnessState BAND_* values, by number.
BAND_NAMES = {0: "not evaluated", 1: "below band", 2: "in band", 3: "above band", 4: "wrong direction"}
AXIS_JOINTS = ("revolute", "prismatic", "cylindrical", "cylinder_plane")
PLANE_JOINTS = ("planar", "cylinder_plane", "sphere_plane")
POINT_JOINTS = ("spherical", "sphere_plane")


class NewestSlot:
    """The newest value put, with a version that grows on every put; readers skip what they have seen.

    The ROS callbacks only put (no conversion, no waiting), the view's thread takes: the physics'
    executor never waits for the browser.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value = None
        self._version = 0

    def put(self, value) -> None:
        with self._lock:
            self._value = value
            self._version += 1

    def take(self, seen_version: int) -> tuple[int, object | None]:
        """(version, value) if something newer than ``seen_version`` was put, else (seen_version, None)."""
        with self._lock:
            if self._version == seen_version:
                return seen_version, None
            return self._version, self._value

    @property
    def version(self) -> int:
        with self._lock:
            return self._version


class EventQueue:
    """Every event message, in arrival order, until the view's thread drains them (events are not
    thinned like states: each one is a line of the list)."""

    def __init__(self, max_pending: int = 10000) -> None:
        self._lock = threading.Lock()
        self._pending: deque = deque(maxlen=max_pending)

    def put(self, value) -> None:
        with self._lock:
            self._pending.append(value)

    def drain(self) -> list:
        with self._lock:
            taken = list(self._pending)
            self._pending.clear()
        return taken


@dataclass
class EventList:
    """The lines of the view's event list, newest first, at most ``max_lines``."""

    max_lines: int = 200
    lines: deque = field(default_factory=deque)
    count: int = 0

    def add(self, line: str) -> None:
        self.lines.appendleft(line)
        while len(self.lines) > self.max_lines:
            self.lines.pop()
        self.count += 1


def event_kind_name(kind: int) -> str:
    return EVENT_KIND_NAMES.get(int(kind), f"kind {int(kind)}")


def event_line(time_s: float, kind: int, parts, constraints, joint_type: str, value: float, message: str) -> str:
    """One line of the event list: ``12.345 s  joint formed  block, peg  (cylindrical)  message``."""
    words = [f"{time_s:.3f} s", event_kind_name(kind).replace("_", " ")]
    if parts:
        words.append(", ".join(parts))
    if joint_type:
        words.append(f"({joint_type})")
    if constraints:
        words.append("[" + ", ".join(constraints) + "]")
    if value is not None and math.isfinite(value):
        words.append(f"{value:.4g}")
    if message:
        words.append("- " + message)
    return "  ".join(words)


@dataclass(frozen=True)
class StiffnessView:
    """The stiffness panel's fields (a StiffnessState, unit suffixes as in the message)."""

    part: str
    grasped: bool
    constrained: bool
    force_stiffness_n_per_m: float
    torque_stiffness_nm_per_rad: float
    clamp_active: bool
    displacement_ratio: float
    rotation_ratio: float
    band: int
    rotation_band: int
    force_n: float
    torque_nm: float
    hard_to_assemble: bool


def _ratio(value: float) -> str:
    return f"{value:.3f}" if math.isfinite(value) else "-"


def stiffness_markdown(state: StiffnessView | None) -> str:
    """The stiffness panel as Markdown (a table the browser shows as text)."""
    if state is None:
        return "*no stiffness state yet*"
    held = state.part if state.grasped and state.part else "nothing"
    space = "constrained" if state.constrained else "free"
    rows = [
        ("held part", f"**{held}** ({space} space)"),
        ("Cf force stiffness", f"{state.force_stiffness_n_per_m:.1f} N/m{' (clamped)' if state.clamp_active else ''}"),
        ("Cs torque stiffness", f"{state.torque_stiffness_nm_per_rad:.4g} N m/rad"),
        ("beta/alpha translation", f"{_ratio(state.displacement_ratio)} ({BAND_NAMES.get(state.band, state.band)})"),
        ("beta/alpha rotation", f"{_ratio(state.rotation_ratio)} ({BAND_NAMES.get(state.rotation_band, state.rotation_band)})"),
        ("band", "[0.8, 1.1]"),
        ("force", f"{state.force_n:.3f} N{' HARD TO ASSEMBLE' if state.hard_to_assemble else ''}"),
        ("torque", f"{state.torque_nm:.4f} N m"),
    ]
    return "| | |\n|---|---|\n" + "\n".join(f"| {name} | {value} |" for name, value in rows)


def parts_markdown(rows: list[tuple[str, np.ndarray, bool, bool]], sim_time_s: float | None) -> str:
    """Part positions [mm] as Markdown: (name, position [m], grasped, constrained) per part."""
    if not rows:
        return "*no part states yet*"
    header = f"t = {sim_time_s:.3f} s\n\n" if sim_time_s is not None else ""
    lines = ["| part | x, y, z [mm] | |", "|---|---|---|"]
    for name, position_m, grasped, constrained in rows:
        flags = " ".join(word for word, on in (("held", grasped), ("constrained", constrained)) if on)
        lines.append(f"| {name} | {position_m[0] * 1e3:.1f}, {position_m[1] * 1e3:.1f}, {position_m[2] * 1e3:.1f} | {flags} |")
    return header + "\n".join(lines)


def xyzw_to_wxyz(quaternion_xyzw) -> np.ndarray:
    q = np.asarray(quaternion_xyzw, dtype=float)
    return np.array([q[3], q[0], q[1], q[2]])


def wxyz_to_xyzw(quaternion_wxyz) -> np.ndarray:
    q = np.asarray(quaternion_wxyz, dtype=float)
    return np.array([q[1], q[2], q[3], q[0]])


def wxyz_z_to(direction) -> np.ndarray:
    """A rotation (w, x, y, z) taking +z onto ``direction`` (drawn glyphs are made along z)."""
    d = np.asarray(direction, dtype=float)
    norm = np.linalg.norm(d)
    if not norm > 0.0:
        return np.array([1.0, 0.0, 0.0, 0.0])
    d = d / norm
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    sin_angle, cos_angle = np.linalg.norm(axis), float(z @ d)
    if sin_angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0]) if cos_angle > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    rotvec = axis / sin_angle * math.atan2(sin_angle, cos_angle)
    return xyzw_to_wxyz(Rotation.from_rotvec(rotvec).as_quat())


@dataclass(frozen=True)
class JointGlyph:
    """What the view draws for a joint, in the scene frame: an axis line, a plane and/or a centre point."""

    name: str
    joint_type: str
    parent: str
    axis_segment_m: np.ndarray | None   # (2, 3) [m], the axis drawn through its point
    plane_center_m: np.ndarray | None   # (3,) [m]
    plane_wxyz: np.ndarray | None       # rotation taking +z onto the plane normal
    center_m: np.ndarray | None         # (3,) [m], sphere centre or the fixed child's origin


def joint_glyph(name: str, joint_type: str, parent: str, parent2world: np.ndarray, axis_point_m, axis_direction, plane_point_m,
                plane_normal, center_m, child2parent: np.ndarray, half_length_m: float = 0.04) -> JointGlyph:
    """The glyph of one joint whose geometry is in its parent's frame, expressed in the frame
    ``parent2world`` (4x4) maps the parent to: the identity draws it in the parent's own frame."""
    rotation, origin = parent2world[:3, :3], parent2world[:3, 3]

    def point(p) -> np.ndarray:
        return rotation @ np.asarray(p, dtype=float) + origin

    axis = plane = centre = None
    plane_wxyz = None
    direction = rotation @ np.asarray(axis_direction, dtype=float)
    if joint_type in AXIS_JOINTS and np.linalg.norm(direction) > 0.0:
        direction = direction / np.linalg.norm(direction)
        p = point(axis_point_m)
        axis = np.stack([p - half_length_m * direction, p + half_length_m * direction])
    normal = rotation @ np.asarray(plane_normal, dtype=float)
    if joint_type in PLANE_JOINTS and np.linalg.norm(normal) > 0.0:
        plane, plane_wxyz = point(plane_point_m), wxyz_z_to(normal)
    if joint_type in POINT_JOINTS:
        centre = point(center_m)
    elif joint_type == "fixed":
        centre = (parent2world @ child2parent)[:3, 3]
    return JointGlyph(name, joint_type, parent, axis, plane, plane_wxyz, centre)


def contact_segments(positions_m: np.ndarray, normals: np.ndarray, length_m: float = 0.01) -> np.ndarray:
    """(N, 2, 3) [m] segments from each contact point along its unit normal, ``length_m`` long."""
    positions_m = np.asarray(positions_m, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    return np.stack([positions_m, positions_m + length_m * normals], axis=1)


def highlight_rgb(rgba) -> tuple[int, int, int]:
    """The held part's colour: its own, lightened halfway to white (8-bit RGB)."""
    rgb = np.asarray(rgba[:3], dtype=float)
    red, green, blue = (int(round(255 * v)) for v in 0.5 * (rgb + 1.0))
    return red, green, blue


def rgb8(rgba) -> tuple[int, int, int]:
    red, green, blue = (int(round(255 * float(v))) for v in rgba[:3])
    return red, green, blue


class VirtualHand:
    """The browser's hand: a pose set by the gizmo and a grasp flag set by the button or key.

    Set from viser's thread, read by the node's timer; every read gives one consistent sample.
    """

    def __init__(self, position_m, quaternion_xyzw=(0.0, 0.0, 0.0, 1.0)) -> None:
        self._lock = threading.Lock()
        self._position_m = self._checked_position(position_m)
        self._quaternion_xyzw = self._checked_quaternion(quaternion_xyzw)
        self._grasping = False
        self.pose_updates = 0
        self.grasp_changes = 0

    @staticmethod
    def _checked_position(position_m) -> np.ndarray:
        p = np.asarray(position_m, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"virtual hand position must be 3 finite numbers [m], got {position_m!r}")
        return p

    @staticmethod
    def _checked_quaternion(quaternion_xyzw) -> np.ndarray:
        return authored_quaternion(np.asarray(quaternion_xyzw, dtype=float).reshape(-1), "virtual hand orientation")

    def set_pose(self, position_m, quaternion_xyzw) -> None:
        position, quaternion = self._checked_position(position_m), self._checked_quaternion(quaternion_xyzw)
        with self._lock:
            self._position_m, self._quaternion_xyzw = position, quaternion
            self.pose_updates += 1

    def set_grasping(self, grasping: bool) -> None:
        with self._lock:
            if bool(grasping) != self._grasping:
                self._grasping = bool(grasping)
                self.grasp_changes += 1

    def toggle_grasp(self) -> bool:
        with self._lock:
            self._grasping = not self._grasping
            self.grasp_changes += 1
            return self._grasping

    def sample(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """(position [m], quaternion (x, y, z, w), grasping)."""
        with self._lock:
            return self._position_m.copy(), self._quaternion_xyzw.copy(), self._grasping


def glove_positions_rad(grasping: bool, joint_count: int, open_rad: float = 0.1, closed_rad: float = 1.4) -> np.ndarray:
    """Finger joint positions [rad] of a glove that is closed (grasping) or open: all joints alike."""
    return np.full(joint_count, closed_rad if grasping else open_rad, dtype=float)
