"""``virdas_msgs/PartStateArray`` serialized to CDR with one precompiled ``struct`` per scene.

The physics publishes every part's state at its publish rate (up to 1 kHz). Built as rclpy message
objects (a Python object per pose, point, quaternion and vector, each field set through a checking
property) and serialized by rclpy, one array costs about 80 us for 2 parts and 250 us for 11: a
quarter of a core for the mechanism at 1 kHz. The array's layout depends only on the part names,
which a scene fixes, so the bytes are packed by one ``struct.Struct`` built once, and rclpy
publishes them as they are (``Publisher.publish`` takes serialized bytes). test/ros/test_part_states_cdr.py
checks the bytes against rclpy's own serialization and reads them back with rclpy and rosbags.

CDR here is what rmw_fastrtps writes for ROS 2: a 4-byte encapsulation header (little endian),
then the fields in order, each aligned to its size relative to the end of that header; strings
as a uint32 length (with the terminating NUL), the bytes and the NUL; sequences as a uint32 count.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Sequence

import numpy as np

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
