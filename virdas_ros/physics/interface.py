"""The physics engine interface: the ``PhysicsEngine`` protocol and the data it exchanges.

Numpy and scipy only: no PyBullet, no numba. The implementations are
``virdas_ros.physics.engine.BulletEngine`` (PyBullet, contacts) and
``virdas_ros.physics.reference_engine.ReferenceEngine`` (the RK4 reference integrator, no
contacts); ``virdas_ros.physics.factory.make_engine`` builds either.

Interface (dm_control style): ``step(n)``, ``time``, ``timestep``, ``get_state()`` /
``set_state()``, plus the inputs of the assembly loop (``apply_wrench``, ``set_joints``,
``command_displacement``) and its outputs (``part_outputs``, ``contacts``). A diverging step
is not an exception: it is rolled back and reported in the ``StepResult``. Bad input (an
unknown part, a non-finite vector, an impossible joint) raises
``virdas_ros.core.errors.PhysicsError``.

Frames: the *scene frame* is the world; a part's *part frame* is its mesh's frame; its *COM
frame* has the part frame's axes and its origin at the centre of mass. Poses are (position [m],
quaternion xyzw) or (4, 4) homogeneous matrices, velocities are in the scene frame, the angular
one about the COM. Time is the engine's own [s].
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from virdas_ros.core.errors import InputError, PhysicsError
from virdas_ros.core.joint_motion import WORLD, JointDef

MODES = ("physical", "geometric")
DEFAULT_TIMESTEP_S = 1e-3


@dataclass(frozen=True)
class GuardLimits:
    """A state beyond these is "exploding" and is rolled back: speed [m/s], spin [rad/s], distance from the origin [m]."""

    max_speed_m_s: float = 50.0
    max_spin_rad_s: float = 2000.0
    max_distance_m: float = 100.0


@dataclass(frozen=True)
class StepResult:
    """Outcome of ``step``. ``rolled_back``: the state diverged and was restored (``message`` says why,
    ``parts`` which). ``joint_error_m``/``joint_error_rad``: largest joint violation after the step."""

    ok: bool
    time_s: float
    steps: int
    rolled_back: bool = False
    message: str = ""
    parts: tuple[str, ...] = ()
    joint_error_m: float = 0.0
    joint_error_rad: float = 0.0


@dataclass(frozen=True)
class JointChanges:
    """Names of the joints added, changed (ranges only, anchors kept) and removed by ``set_joints``."""

    added: tuple[str, ...] = ()
    changed: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()


@dataclass(frozen=True)
class PartState:
    """One part: COM frame pose in the scene frame, twist in the scene frame."""

    name: str
    position_m: np.ndarray
    quaternion_xyzw: np.ndarray
    linear_m_s: np.ndarray
    angular_rad_s: np.ndarray
    fixed: bool
    constrained: bool


@dataclass(frozen=True)
class PartOutputs:
    """Every part at once, in ``part_names`` order, for publishing: part (mesh) frame positions (n, 3) [m]
    and quaternions (n, 4) xyzw (the COM frame has the same axes), COM positions (n, 3) [m], linear (n, 3)
    [m/s] and angular (n, 3) [rad/s] velocities (scene frame), fixed and constrained flags (n,)."""

    names: tuple[str, ...]
    part_positions_m: np.ndarray
    quaternions_xyzw: np.ndarray
    com_positions_m: np.ndarray
    linear_m_s: np.ndarray
    angular_rad_s: np.ndarray
    fixed: tuple[bool, ...]
    constrained: tuple[bool, ...]


@dataclass(frozen=True)
class EngineState:
    """A snapshot for ``set_state``: time [s] and, per part in ``names`` order, COM-frame
    positions (n, 3) [m], quaternions (n, 4) xyzw, linear (n, 3) [m/s] and angular (n, 3) [rad/s] velocities."""

    time_s: float
    names: tuple[str, ...]
    positions_m: np.ndarray
    quaternions_xyzw: np.ndarray
    linear_m_s: np.ndarray
    angular_rad_s: np.ndarray


@dataclass(frozen=True)
class ContactRecord:
    """A contact record (paper 1.2); vectors in the scene frame. See virdas_msgs/ContactConstraint."""

    id: int
    master: str
    slave: str
    type: int
    position_m: np.ndarray
    edge_master: np.ndarray
    edge_slave: np.ndarray
    normal: np.ndarray
    restitution: float
    friction_model: int
    friction_coefficient: float
    penetration_m: float
    normal_force_n: float
    exact: bool


@dataclass(frozen=True)
class ContactSet:
    """The current contact records and the ids that appeared and disappeared since the last call."""

    records: tuple[ContactRecord, ...]
    added: frozenset[int]
    removed: frozenset[int]

    @property
    def changed(self) -> bool:
        return bool(self.added or self.removed)


@runtime_checkable
class PhysicsEngine(Protocol):
    """What the physics node, the ``virdas run`` command and the checkpoint need from a physics engine.

    Parts are named as in the scene; ``"world"`` (``core.joint_motion.WORLD``) is the scene frame
    as a joint's parent. A fixed part never moves. An unknown part name raises PhysicsError.
    """

    @property
    def time(self) -> float:
        """Engine time [s]: 0 when made, ``timestep`` more after every step that is not rolled back,
        the snapshot's after ``set_state``."""
        ...

    @property
    def timestep(self) -> float:
        """The fixed step [s]."""
        ...

    @property
    def part_names(self) -> tuple[str, ...]:
        """Every part of the scene, in the scene's order (the order of ``EngineState`` and ``PartOutputs``)."""
        ...

    @property
    def mode(self) -> str:
        """One of ``MODES``: "physical" (forces, dynamics: ``apply_wrench``) or "geometric" (parts follow
        ``command_displacement`` within their joints' free motion, no dynamics). Implementations let it be set."""
        ...

    @property
    def joints(self) -> dict[str, JointDef]:
        """The realized joints by name (ranges measured from the anchors they formed on)."""
        ...

    def close(self) -> None:
        """Release what the engine holds (a PyBullet client); the engine is not used after."""
        ...

    # --- stepping and state -------------------------------------------------------------------
    def step(self, steps: int = 1) -> StepResult:
        """Advance ``steps`` timesteps with the inputs given since the last step (consumed by the first);
        a diverging step is rolled back and ends the call early (``StepResult.rolled_back``)."""
        ...

    def get_state(self) -> EngineState:
        """A snapshot of time and every part's COM pose and twist (scene frame)."""
        ...

    def set_state(self, state: EngineState) -> None:
        """Restore a snapshot from ``get_state`` (same parts, else PhysicsError); joints keep their anchors."""
        ...

    # --- poses ----------------------------------------------------------------------------------
    def part2world(self, part: str) -> np.ndarray:
        """The part (mesh) frame in the scene frame, (4, 4) [m]."""
        ...

    def com2world(self, part: str) -> np.ndarray:
        """The part's COM frame (part axes, origin at the COM) in the scene frame, (4, 4) [m]."""
        ...

    def com_state(self, part: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One part's COM position (3,) [m], orientation (4,) quaternion xyzw, linear (3,) [m/s] and
        angular (3,) [rad/s] velocity, all in the scene frame."""
        ...

    def part_states(self) -> list[PartState]:
        """Every part's ``PartState``, in ``part_names`` order."""
        ...

    def part_outputs(self) -> PartOutputs:
        """Every part's frames and velocities in one batch, in ``part_names`` order (for publishing)."""
        ...

    # --- inputs ----------------------------------------------------------------------------------
    def apply_wrench(self, part: str, force_world_n, torque_world_nm) -> None:
        """Add a force (3,) [N] and a torque (3,) [N m], scene frame, at the part's COM for the next step
        (physical mode); calls before one step add up."""
        ...

    def apply_wrench_com(self, part: str, force_com_n, torque_com_nm) -> None:
        """``apply_wrench`` with the force [N] and torque [N m] given in the part's COM frame."""
        ...

    def command_displacement(self, part: str, translation_world_m, rotation_world_rad) -> None:
        """Geometric mode: move the part by a translation (3,) [m] and a rotation vector (3,) [rad] about
        its COM, scene frame, at the next step, within its joints' free motion; calls before one step add up."""
        ...

    # --- joints ----------------------------------------------------------------------------------
    def validate_joint(self, joint: JointDef) -> None:
        """Raise PhysicsError if the engine cannot realize ``joint`` (an unknown part, two fixed parts)."""
        ...

    def set_joints(self, joints: Iterable[JointDef]) -> JointChanges:
        """Make the engine's joints exactly ``joints``: new ones form at the parts' current poses, ones
        whose geometry is kept change their ranges only, the rest go. Validated first: a bad joint
        raises PhysicsError and nothing changes."""
        ...

    def joint_errors(self) -> dict[str, tuple[float, float]]:
        """Current violation of every joint: (translation [m], rotation [rad])."""
        ...

    def joint_coordinates(self, name: str) -> dict[str, float]:
        """A joint's coordinates measured from its anchors' zero ([m], [rad]; see core.joint_motion.joint_coordinates)."""
        ...

    # --- outputs ---------------------------------------------------------------------------------
    def contacts(self, refresh: bool = False) -> ContactSet:
        """The contact records (scene frame) with ids stable from call to call; ``refresh``: find them on
        the current poses first (after ``set_state``) rather than take those of the last step."""
        ...


@runtime_checkable
class InterferenceReporting(Protocol):
    """What an engine whose geometric mode stops parts at contact adds (BulletEngine; the physics node
    reports interference episodes only for an engine that has it)."""

    def blocked(self) -> dict[str, dict[str, float]]:
        """What the last geometric step stopped at contact: moved part -> {part or "world" it would have
        entered: the depth [m] its commanded pose had}."""
        ...

    def penetration(self, part: str, com_position_m, com_quat_xyzw) -> dict[str, float]:
        """The depth [m] by which ``part`` with its COM frame at this pose (scene frame) would enter each
        part (or "world") it would overlap; the part stays where it is."""
        ...


# --- helpers the implementations share -------------------------------------------------------------
class EngineBase:
    """What every engine shares: its clock, its parts by name, the mode check, and the checks of a
    joint list and of a step count. A subclass sets ``_time``, ``_timestep``, ``_names`` and
    ``_index`` (part name to index) and answers :meth:`_is_fixed`; :meth:`_enter_mode` is its hook
    for a change of mode."""

    _time: float
    _timestep: float
    _names: tuple[str, ...]
    _index: dict[str, int]
    _mode: str

    @property
    def time(self) -> float:
        return self._time

    @property
    def timestep(self) -> float:
        return self._timestep

    @property
    def part_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, value: str) -> None:
        if value not in MODES:
            raise PhysicsError(f"mode {value!r}: expected one of {', '.join(MODES)}")
        self._enter_mode(value)
        self._mode = value

    def _enter_mode(self, value: str) -> None:
        """Called before the mode becomes ``value`` (a checked mode)."""

    def _is_fixed(self, part: str) -> bool:
        raise NotImplementedError

    def index_of(self, part: str, what: str = "part") -> int:
        try:
            return self._index[part]
        except KeyError:
            raise PhysicsError(f"{what}: unknown part {part!r}; parts are {', '.join(self._index)}") from None

    def validate_joint(self, joint: JointDef) -> None:
        """Raise PhysicsError if the joint names an unknown part or joins two fixed parts."""
        for role, part in (("parent", joint.parent), ("child", joint.child)):
            if part != WORLD and part not in self._index:
                raise PhysicsError(f"joint {joint.name!r}: unknown {role} part {part!r}; parts are {', '.join(self._index)}")
        if self._is_fixed(joint.child) and (joint.parent == WORLD or self._is_fixed(joint.parent)):
            raise PhysicsError(f"joint {joint.name!r}: both {joint.parent!r} and {joint.child!r} are fixed; nothing can move")

    def _validated_joints(self, joints: Iterable[JointDef]) -> list[JointDef]:
        """``joints`` as a list, each validated, with no name twice; PhysicsError otherwise."""
        joints = list(joints)
        names = [joint.name for joint in joints]
        if len(set(names)) != len(names):
            raise PhysicsError(f"set_joints: duplicate joint names in {names}")
        for joint in joints:
            self.validate_joint(joint)
        return joints

    @staticmethod
    def _checked_steps(steps: object) -> int:
        if not isinstance(steps, int) or steps < 1:
            raise PhysicsError(f"step: expected a positive number of steps, got {steps!r}")
        return steps


def checked_vector(value, caller: str, part: str, name: str) -> np.ndarray:
    """``value`` as a finite (3,) float array, else PhysicsError naming ``caller``, the part and the
    argument (the message is built only on an error: this runs every step)."""
    array = np.asarray(value, dtype=float)
    if array.shape != (3,):
        raise PhysicsError(f"{caller} {part!r} {name}: expected shape (3,), got {array.shape}")
    x, y, z = array.tolist()  # three scalar tests: a numpy reduction costs more than the rest of the check
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise PhysicsError(f"{caller} {part!r} {name}: non-finite value {array.tolist()}")
    return array


def same_joint_geometry(a: JointDef, b: JointDef, tolerance: float = 1e-9) -> bool:
    """Same type, parts, axes, planes and centres (ranges aside): ``set_joints`` keeps such a joint's anchors."""
    if (a.type, a.parent, a.child) != (b.type, b.parent, b.child):
        return False
    for name in ("axis_point_m", "axis_direction", "plane_point_m", "plane_normal", "center_m"):
        x, y = getattr(a, name), getattr(b, name)
        if (x is None) != (y is None) or (x is not None and not np.allclose(x, y, atol=tolerance)):
            return False
    return True


def outputs_from_part_states(engine: PhysicsEngine) -> PartOutputs:
    """``PartOutputs`` from an engine's ``part_states`` and ``part2world`` (an engine without a batched path)."""
    states = engine.part_states()
    names = tuple(state.name for state in states)
    part_positions = np.array([engine.part2world(name)[:3, 3] for name in names]).reshape(-1, 3)
    return PartOutputs(names, part_positions, np.array([s.quaternion_xyzw for s in states]).reshape(-1, 4),
                       np.array([s.position_m for s in states]).reshape(-1, 3),
                       np.array([s.linear_m_s for s in states]).reshape(-1, 3),
                       np.array([s.angular_rad_s for s in states]).reshape(-1, 3),
                       tuple(s.fixed for s in states), tuple(s.constrained for s in states))


def joint_def_from_fields(name: str, joint_type: str, parent: str, child: str, **fields) -> JointDef:
    """A JointDef built from message-like fields, with InputError turned into PhysicsError."""
    try:
        return JointDef.make(name, joint_type, parent, child, **fields)
    except InputError as error:
        raise PhysicsError(str(error)) from None


__all__ = (
    "DEFAULT_TIMESTEP_S", "MODES", "ContactRecord", "ContactSet", "EngineState", "GuardLimits", "InterferenceReporting",
    "JointChanges", "PartOutputs", "PartState", "PhysicsEngine", "StepResult", "checked_vector", "joint_def_from_fields",
    "outputs_from_part_states", "same_joint_geometry",
)
