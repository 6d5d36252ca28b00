"""The newest message of a stream, kept serialized and decoded only when a node reads it.

rclpy builds a Python object for every nested message it deserializes: a part-state array costs
about 25 us per part (276 us for the 11-part mechanism), more than everything else its subscribers do
with it. The physics publishes part states at 1 kHz, and the stiffness controller and the constraint
manager act at the hand's rate or their own (100 Hz); deserializing every array would take them a
large share of a core for states that the next one replaces. A raw subscription hands over the
serialized bytes instead: the header stamp is read from them directly (in CDR a message's header
comes first), and the message is decoded once, when it is read.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Generic, TypeVar

from virdas_ros.core.errors import InputError

Message = TypeVar("Message")

# CDR encapsulation (2 bytes representation, 2 bytes options), then the header's stamp: int32 sec, uint32 nanosec.
_REPRESENTATION = slice(0, 2)
_LITTLE_ENDIAN, _BIG_ENDIAN = b"\x00\x01", b"\x00\x00"
_STAMP_LE, _STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")
_STAMP_OFFSET = 4


def header_stamp(data: bytes) -> tuple[int, int]:
    """(sec, nanosec) of the header stamp of a serialized (CDR) message whose first field is a ``std_msgs/Header``."""
    representation = bytes(data[_REPRESENTATION])
    if representation == _LITTLE_ENDIAN:
        return _STAMP_LE.unpack_from(data, _STAMP_OFFSET)
    if representation == _BIG_ENDIAN:
        return _STAMP_BE.unpack_from(data, _STAMP_OFFSET)
    raise InputError(f"not a CDR message (representation {representation.hex()}, {len(data)} bytes)")


class NewestMessage(Generic[Message]):
    """The last message put (serialized), read by ``decode`` at most once, when :meth:`take` is called."""

    def __init__(self, decode: Callable[[bytes], Message]) -> None:
        self._decode = decode
        self._data: bytes | None = None
        self.received = 0
        """Messages put so far (each replaces the one before)."""
        self.decoded = 0

    def put(self, data: bytes) -> None:
        self._data = data
        self.received += 1

    @property
    def pending(self) -> bool:
        """Whether a message has been put that :meth:`take` has not returned yet."""
        return self._data is not None

    def take(self) -> Message | None:
        """The newest message put since the last take (decoded now), or None if there is none."""
        data, self._data = self._data, None
        if data is None:
            return None
        self.decoded += 1
        return self._decode(data)
