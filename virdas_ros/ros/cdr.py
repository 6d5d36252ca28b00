"""CDR without rclpy message objects: a stamped message's header stamp, ``virdas_msgs/PartStateArray`` to and
from bytes, the stiffness controller's ``HandSpring`` and ``HandWrench`` to bytes, the spring and a
``geometry_msgs/PoseStamped`` from bytes, with ``struct``.

rclpy builds a Python object, set field by field through checking properties, for every nested message it
serializes or deserializes. The physics publishes every part's state at its publish rate (up to 1 kHz). Built as rclpy message
objects (a Python object per pose, point, quaternion and vector, each field set through a checking
property) and serialized by rclpy, one array costs about 80 us for 2 parts and 250 us for 11: a
quarter of a core for the mechanism at 1 kHz. The array's layout depends only on the part names,
which a scene fixes, so the bytes are packed by one ``struct.Struct`` built once (6 us for 2 parts,
11 us for 11), and rclpy publishes them as they are (``Publisher.publish`` takes serialized bytes). Its readers, which act at the
hand's rate on the newest array, read it back the same way (``decode_part_states``: 6 us for 2 parts
against 78 us for rclpy's deserialization; 45 against 130 us with the checks of each part's sample).
The stiffness controller sends a spring and a wrench with every hand pose, before anything else it does
for that pose: packed, they take 2.2 and 0.4 us, against 28 and 10 us for rclpy's objects and serialization;
its stiffness state too.
test/ros/test_cdr.py checks the bytes against rclpy's own serialization and reads them back
with rclpy and rosbags.

CDR here is what rmw_fastrtps writes for ROS 2: a 4-byte encapsulation header (little endian),
then the fields in order, each aligned to its size relative to the end of that header; strings
as a uint32 length (with the terminating NUL), the bytes and the NUL; sequences as a uint32 count.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.stiffness.records import SpringCommand, StiffnessState
from virdas_ros.physics.interface import PartOutputs

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_DOUBLES_PER_PART = 16  # pose position (3) and orientation xyzw (4), twist linear (3) and angular (3), com (3)


class _Layout:
    """A fixed CDR layout built field by field: the ``struct`` format, and where its alignment padding lies."""

    def __init__(self) -> None:
        self._codes = ["<", "4s"]  # the encapsulation header, then offsets count from its end
        self._padding_ranges: list[tuple[int, int]] = []
        self._offset = 0

    def field(self, code: str, size: int, align: int) -> None:
        padding = -self._offset % align
        if padding:
            self._codes.append(f"{padding}x")
            self._padding_ranges.append((self._offset, self._offset + padding))
        self._codes.append(code)
        self._offset += padding + size

    def string(self, text: str) -> None:
        encoded = len(text.encode()) + 1
        self.field("I", 4, 4)
        self.field(f"{encoded}s", encoded, 1)  # struct pads the bytes with the NUL

    def stamp(self) -> None:
        self.field("i", 4, 4)  # sec
        self.field("I", 4, 4)  # nanosec

    def doubles(self, count: int) -> None:
        self.field(f"{count}d", 8 * count, 8)

    def build(self) -> tuple[struct.Struct, bytes]:
        """The struct, and one byte per serialized byte: 1 where it is alignment padding."""
        packer = struct.Struct("".join(self._codes))
        padding = bytearray(packer.size)
        for begin, end in self._padding_ranges:
            padding[len(_ENCAPSULATION_LE) + begin:len(_ENCAPSULATION_LE) + end] = b"\x01" * (end - begin)
        return packer, bytes(padding)


def _string_values(text: str) -> tuple[int, bytes]:
    encoded = text.encode()
    return len(encoded) + 1, encoded


class PartStatesEncoder:
    """Serializes the part states of one scene: the part names (and their order) and the frame are fixed."""

    def __init__(self, names: Sequence[str], frame_id: str) -> None:
        self.names = tuple(names)
        self.frame_id = frame_id
        layout = _Layout()
        layout.stamp()  # header.stamp
        layout.string(frame_id)
        layout.field("I", 4, 4)  # parts: count
        for name in self.names:
            layout.string(name)
            layout.doubles(_DOUBLES_PER_PART)
            layout.field("3?", 3, 1)  # fixed, constrained, grasped
        self._struct, self._padding = layout.build()
        self._frame = _string_values(frame_id)
        self._names = [_string_values(name) for name in self.names]

    @property
    def size(self) -> int:
        """Bytes of one serialized array."""
        return self._struct.size

    def padding_mask(self) -> bytes:
        """One byte per serialized byte: 1 where it is alignment padding (zero here; CDR leaves it unspecified)."""
        return self._padding

    def encode(self, sec: int, nanosec: int, outputs: PartOutputs, held: Collection[str]) -> bytes:
        """The serialized array of the engine's batched outputs (in ``names`` order); ``held``: the parts the hand holds."""
        if outputs.names != self.names:
            raise ValueError(f"part states of {outputs.names} given to the encoder of {self.names}")
        rows = np.hstack((outputs.part_positions_m, outputs.quaternions_xyzw, outputs.linear_m_s, outputs.angular_rad_s,
                          outputs.com_positions_m)).tolist()
        values: list = [_ENCAPSULATION_LE, sec, nanosec, *self._frame, len(self._names)]
        for name, (length, encoded), row, fixed, constrained in zip(
                self.names, self._names, rows, outputs.fixed, outputs.constrained):
            values += (length, encoded, *row, bool(fixed), bool(constrained), name in held)
        return self._struct.pack(*values)


class _PerPartEncoder:
    """A message whose layout depends on the part's name only (the frame is fixed): one struct per part, built at
    its first use."""

    def __init__(self, frame_id: str) -> None:
        self.frame_id = frame_id
        self._frame = _string_values(frame_id)
        self._layouts: dict[str, tuple[struct.Struct, bytes, tuple[int, bytes]]] = {}

    def _fields(self, layout: _Layout) -> None:
        raise NotImplementedError

    def _layout(self, part: str) -> tuple[struct.Struct, bytes, tuple[int, bytes]]:
        found = self._layouts.get(part)
        if found is None:
            layout = _Layout()
            layout.stamp()  # header.stamp
            layout.string(self.frame_id)
            layout.string(part)
            self._fields(layout)
            found = self._layouts[part] = (*layout.build(), _string_values(part))
        return found

    def padding_mask(self, part: str) -> bytes:
        """One byte per serialized byte of a message about ``part``: 1 where it is alignment padding."""
        return self._layout(part)[1]


class HandWrenchEncoder(_PerPartEncoder):
    """Serializes ``virdas_msgs/HandWrench``: the hand's force [N] and torque [N m] on ``part`` at its COM, scene axes."""

    def _fields(self, layout: _Layout) -> None:
        layout.doubles(6)  # wrench: force, torque

    def encode(self, sec: int, nanosec: int, part: str, force_n: np.ndarray, torque_nm: np.ndarray) -> bytes:
        packer, _, name = self._layout(part)
        return packer.pack(_ENCAPSULATION_LE, sec, nanosec, *self._frame, *name, *force_n.tolist(), *torque_nm.tolist())


class HandSpringEncoder(_PerPartEncoder):
    """Serializes ``virdas_msgs/HandSpring`` (msg_defs/virdas_msgs/msg/HandSpring.msg: every vector in the scene frame)."""

    def _fields(self, layout: _Layout) -> None:
        # target position (3) and orientation (4), Cf, Cs, D, Ds, hand velocity (3) and angular velocity (3),
        # carried force (3): contiguous doubles
        layout.doubles(20)
        layout.field("?", 1, 1)  # geometric
        layout.stamp()  # part_state_stamp
        layout.doubles(7)  # part_com (3), part_orientation (4)

    def encode(self, sec: int, nanosec: int, part: str, spring: SpringCommand, carried_force_n: np.ndarray,
               geometric: bool, part_state_stamp: tuple[int, int], part_com_m: np.ndarray,
               part_quat_xyzw: np.ndarray) -> bytes:
        """``spring`` on ``part`` with the feed-forward ``carried_force_n`` [N], computed against the part state
        stamped ``part_state_stamp`` (sec, nanosec), in which the part's COM and orientation were these."""
        packer, _, name = self._layout(part)
        return packer.pack(_ENCAPSULATION_LE, sec, nanosec, *self._frame, *name,
                           *spring.target_position_m.tolist(), *spring.target_quat_xyzw.tolist(),
                           float(spring.force_stiffness_n_per_m), float(spring.torque_stiffness_nm_per_rad),
                           float(spring.force_damping_n_s_per_m), float(spring.torque_damping_nm_s_per_rad),
                           *spring.hand_velocity_m_s.tolist(), *spring.hand_angular_velocity_rad_s.tolist(),
                           *carried_force_n.tolist(), bool(geometric), *part_state_stamp, *part_com_m.tolist(),
                           *part_quat_xyzw.tolist())


class StiffnessStateEncoder(_PerPartEncoder):
    """Serializes ``virdas_msgs/StiffnessState`` from the core's record of one update (None: nothing held)."""

    _BAND_CODES = {"not_evaluated": 0, "below": 1, "in": 2, "above": 3, "wrong_direction": 4}  # StiffnessState.BAND_*

    def _fields(self, layout: _Layout) -> None:
        layout.field("??", 2, 1)  # grasped, constrained
        layout.field("h", 2, 2)  # mass_class
        layout.doubles(4)  # force and torque stiffness (used), force and torque damping
        layout.field("?", 1, 1)  # clamp_active
        layout.doubles(2)  # displacement_ratio, rotation_ratio
        layout.field("BB", 2, 1)  # band, rotation_band
        layout.doubles(3)  # commanded_displacement_m, force_n, torque_nm
        layout.field("?", 1, 1)  # hard_to_assemble

    def encode(self, sec: int, nanosec: int, state: StiffnessState | None, force_n: float, torque_nm: float) -> bytes:
        """The state of an update whose wrench had magnitudes ``force_n`` [N] and ``torque_nm`` [N m]."""
        if state is None:
            packer, _, name = self._layout("")
            return packer.pack(_ENCAPSULATION_LE, sec, nanosec, *self._frame, *name, False, False, 0, 0.0, 0.0, 0.0, 0.0,
                               False, math.nan, math.nan, 0, 0, 0.0, 0.0, 0.0, False)
        force, torque = state.force, state.torque
        packer, _, name = self._layout(state.part_name)
        return packer.pack(_ENCAPSULATION_LE, sec, nanosec, *self._frame, *name, True, bool(state.constrained),
                           int(state.mass_class), float(force.stiffness_used), float(torque.stiffness_used),
                           float(force.damping), float(torque.damping), bool(force.clamp_active or torque.clamp_active),
                           float(force.ratio), float(torque.ratio), self._BAND_CODES[force.band],
                           self._BAND_CODES[torque.band], float(state.commanded_displacement_m), float(force_n),
                           float(torque_nm), bool(state.hard_to_assemble))


@dataclass(frozen=True)
class DecodedPartStates:
    """A serialized PartStateArray read back: the header, and per part its name, its (16,) row of ``values``
    (pose position (3) [m] and orientation xyzw (4), twist linear (3) [m/s] and angular (3) [rad/s], com (3) [m],
    scene frame) and its flags."""

    sec: int
    nanosec: int
    frame_id: str
    names: list[str]
    values: np.ndarray
    fixed: list[bool]
    constrained: list[bool]
    grasped: list[bool]


_UINT32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_STAMP_BIG_ENDIAN = struct.Struct(">iI")
_ENCAPSULATION_BE = b"\x00\x00"


def header_stamp(data: bytes) -> tuple[int, int]:
    """(sec, nanosec) of the header stamp of a serialized message whose first field is a ``std_msgs/Header``
    (in CDR the stamp follows the 4-byte encapsulation header); InputError for bytes that are not CDR."""
    representation = bytes(data[:2])
    if representation == _ENCAPSULATION_LE[:2]:
        return _STAMP.unpack_from(data, 4)
    if representation == _ENCAPSULATION_BE:
        return _STAMP_BIG_ENDIAN.unpack_from(data, 4)
    raise InputError(f"not a CDR message (representation {representation.hex()}, {len(data)} bytes)")
_PART_VALUES = struct.Struct(f"<{_DOUBLES_PER_PART}d3?")


def decode_part_states(data: bytes) -> DecodedPartStates:
    """Read a serialized (little-endian CDR) PartStateArray without building rclpy message objects;
    InputError for bytes that are not one."""
    try:
        if bytes(data[:2]) != _ENCAPSULATION_LE[:2]:
            raise InputError(f"part states: not a little-endian CDR message (representation {bytes(data[:2]).hex()})")
        sec, nanosec = _STAMP.unpack_from(data, 4)
        offset = 12
        frame_id, offset = _string(data, offset)
        offset += -(offset - 4) % 4
        (count,) = _UINT32.unpack_from(data, offset)
        offset += 4
        names, rows, fixed, constrained, grasped = [], [], [], [], []
        for _ in range(count):
            offset += -(offset - 4) % 4
            name, offset = _string(data, offset)
            offset += -(offset - 4) % 8
            *row, is_fixed, is_constrained, is_grasped = _PART_VALUES.unpack_from(data, offset)
            offset += _PART_VALUES.size
            names.append(name)
            rows.append(row)
            fixed.append(is_fixed)
            constrained.append(is_constrained)
            grasped.append(is_grasped)
    except (struct.error, UnicodeDecodeError) as error:
        raise InputError(f"part states: not a PartStateArray ({len(data)} bytes): {error}") from error
    values = np.array(rows, dtype=float).reshape(len(rows), _DOUBLES_PER_PART)
    return DecodedPartStates(sec, nanosec, frame_id, names, values, fixed, constrained, grasped)


@dataclass(frozen=True)
class DecodedHandSpring:
    """A serialized ``virdas_msgs/HandSpring`` read back: its stamp, part ("" = nothing held), ``values`` (20,) in
    the message's order (target position (3) [m] and orientation xyzw (4), Cf, Cs, D, Ds, hand velocity (3) [m/s]
    and angular velocity (3) [rad/s], carried force (3) [N], scene frame) and ``geometric``."""

    sec: int
    nanosec: int
    part: str
    values: np.ndarray
    geometric: bool
    frame_id: str = ""

    @property
    def stamp_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec


_SPRING_VALUES = struct.Struct("<20d?")


def decode_hand_spring(data: bytes) -> DecodedHandSpring:
    """Read a serialized (little-endian CDR) HandSpring without building rclpy message objects (the physics takes
    one per hand pose); InputError for bytes that are not one. The part state it was computed on is not read."""
    try:
        sec, nanosec, frame_id, offset = _header(data, "hand spring")
        offset += -(offset - 4) % 4
        part, offset = _string(data, offset)
        offset += -(offset - 4) % 8
        *values, geometric = _SPRING_VALUES.unpack_from(data, offset)
    except (struct.error, UnicodeDecodeError) as error:
        raise InputError(f"hand spring: not a HandSpring ({len(data)} bytes): {error}") from error
    return DecodedHandSpring(sec, nanosec, part, np.array(values, dtype=float), bool(geometric), frame_id)


@dataclass(frozen=True)
class DecodedPose:
    """A serialized ``geometry_msgs/PoseStamped`` read back: its stamp, frame and ``values`` (7,): position (3) [m]
    and orientation xyzw (4), unchecked."""

    sec: int
    nanosec: int
    frame_id: str
    values: np.ndarray

    @property
    def stamp_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec


_POSE_VALUES = struct.Struct("<7d")


def decode_pose_stamped(data: bytes) -> DecodedPose:
    """Read a serialized (little-endian CDR) PoseStamped without rclpy's message objects (the physics takes every
    hand pose); InputError for bytes that are not one."""
    try:
        sec, nanosec, frame_id, offset = _header(data, "pose")
        offset += -(offset - 4) % 8
        values = _POSE_VALUES.unpack_from(data, offset)
    except (struct.error, UnicodeDecodeError) as error:
        raise InputError(f"pose: not a PoseStamped ({len(data)} bytes): {error}") from error
    return DecodedPose(sec, nanosec, frame_id, np.array(values, dtype=float))


def _header(data: bytes, what: str) -> tuple[int, int, str, int]:
    """The ``std_msgs/Header`` a little-endian CDR message starts with: stamp (sec, nanosec), frame_id, and the
    offset after it; InputError for another representation, struct.error for bytes too short."""
    if bytes(data[:2]) != _ENCAPSULATION_LE[:2]:
        raise InputError(f"{what}: not a little-endian CDR message (representation {bytes(data[:2]).hex()})")
    sec, nanosec = _STAMP.unpack_from(data, 4)
    frame_id, offset = _string(data, 12)
    return sec, nanosec, frame_id, offset


def _string(data: bytes, offset: int) -> tuple[str, int]:
    """A CDR string at ``offset`` (already aligned): its text and the offset after it."""
    (length,) = _UINT32.unpack_from(data, offset)
    end = offset + 4 + length
    if length == 0 or end > len(data):
        raise struct.error(f"string of length {length} at {offset}")
    return bytes(data[offset + 4:end - 1]).decode(), end
