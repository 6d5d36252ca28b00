"""CDR without rclpy message objects: a stamped message's header stamp, and ``virdas_msgs/PartStateArray``
to and from bytes with ``struct``.

rclpy builds a Python object, set field by field through checking properties, for every nested message it
serializes or deserializes. The physics publishes every part's state at its publish rate (up to 1 kHz). Built as rclpy message
objects (a Python object per pose, point, quaternion and vector, each field set through a checking
property) and serialized by rclpy, one array costs about 80 us for 2 parts and 250 us for 11: a
quarter of a core for the mechanism at 1 kHz. The array's layout depends only on the part names,
which a scene fixes, so the bytes are packed by one ``struct.Struct`` built once (6 us for 2 parts,
11 us for 11), and rclpy publishes them as they are (``Publisher.publish`` takes serialized bytes). Its readers, which act at the
hand's rate on the newest array, read it back the same way (``decode_part_states``: 6 us for 2 parts
against 78 us for rclpy's deserialization; 45 against 130 us with the checks of each part's sample).
test/ros/test_cdr.py checks the bytes against rclpy's own serialization and reads them back
with rclpy and rosbags.

CDR here is what rmw_fastrtps writes for ROS 2: a 4-byte encapsulation header (little endian),
then the fields in order, each aligned to its size relative to the end of that header; strings
as a uint32 length (with the terminating NUL), the bytes and the NUL; sequences as a uint32 count.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.physics.interface import PartOutputs

_ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_DOUBLES_PER_PART = 16  # pose position (3) and orientation xyzw (4), twist linear (3) and angular (3), com (3)


class PartStatesEncoder:
    """Serializes the part states of one scene: the part names (and their order) and the frame are fixed."""

    def __init__(self, names: Sequence[str], frame_id: str) -> None:
        self.names = tuple(names)
        self.frame_id = frame_id
        layout = ["<", "4s"]  # the encapsulation header, then offsets count from its end
        padding_ranges: list[tuple[int, int]] = []
        offset = 0

        def field(code: str, size: int, align: int) -> None:
            nonlocal offset
            padding = -offset % align
            if padding:
                layout.append(f"{padding}x")
                padding_ranges.append((offset, offset + padding))
            layout.append(code)
            offset += padding + size

        def string(text: str) -> None:
            encoded = len(text.encode()) + 1
            field("I", 4, 4)
            field(f"{encoded}s", encoded, 1)  # struct pads the bytes with the NUL

        field("i", 4, 4)  # header.stamp.sec
        field("I", 4, 4)  # header.stamp.nanosec
        string(frame_id)
        field("I", 4, 4)  # parts: count
        for name in self.names:
            string(name)
            field(f"{_DOUBLES_PER_PART}d", 8 * _DOUBLES_PER_PART, 8)
            field("3?", 3, 1)  # fixed, constrained, grasped
        self._struct = struct.Struct("".join(layout))
        self._padding = bytearray(self._struct.size)
        for begin, end in padding_ranges:
            self._padding[len(_ENCAPSULATION_LE) + begin:len(_ENCAPSULATION_LE) + end] = b"\x01" * (end - begin)
        frame = frame_id.encode()
        self._frame = (len(frame) + 1, frame)
        self._names = [(len(name.encode()) + 1, name.encode()) for name in self.names]

    @property
    def size(self) -> int:
        """Bytes of one serialized array."""
        return self._struct.size

    def padding_mask(self) -> bytes:
        """One byte per serialized byte: 1 where it is alignment padding (zero here; CDR leaves it unspecified)."""
        return bytes(self._padding)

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


def _string(data: bytes, offset: int) -> tuple[str, int]:
    """A CDR string at ``offset`` (already aligned): its text and the offset after it."""
    (length,) = _UINT32.unpack_from(data, offset)
    end = offset + 4 + length
    if length == 0 or end > len(data):
        raise struct.error(f"string of length {length} at {offset}")
    return bytes(data[offset + 4:end - 1]).decode(), end
