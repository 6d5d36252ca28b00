"""The newest message of a raw stream: its stamp read from the serialized bytes, decoded once when read."""

import struct

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from virdas_msgs.msg import PartState, PartStateArray
from virdas_ros.core.errors import InputError
from virdas_ros.ros.newest_message import NewestMessage, header_stamp


def states(sec: int, nanosec: int, *names: str) -> PartStateArray:
    message = PartStateArray(parts=[PartState(name=name) for name in names])
    message.header.stamp.sec, message.header.stamp.nanosec, message.header.frame_id = sec, nanosec, "scene"
    return message


@pytest.mark.parametrize("sec, nanosec", [(0, 0), (12, 345), (-3, 999_999_999), (2**31 - 1, 2**32 - 1)])
def test_the_header_stamp_is_read_from_the_serialized_message(sec, nanosec) -> None:
    assert header_stamp(serialize_message(states(sec, nanosec, "peg", "block"))) == (sec, nanosec)


def test_a_big_endian_stamp_is_read_and_anything_else_is_refused() -> None:
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 7, 8) + b"\x00" * 8
    assert header_stamp(big_endian) == (7, 8)
    with pytest.raises(InputError, match="not a CDR message"):
        header_stamp(b"\x00\x07\x00\x00" + b"\x00" * 12)


def test_only_the_newest_message_is_decoded_and_only_once() -> None:
    newest = NewestMessage(lambda data: deserialize_message(data, PartStateArray))
    assert not newest.pending and newest.take() is None
    for sec in range(5):
        newest.put(serialize_message(states(sec, 0, f"part{sec}")))
    assert newest.pending and newest.received == 5
    message = newest.take()
    assert message is not None and message.header.stamp.sec == 4 and [p.name for p in message.parts] == ["part4"]
    assert newest.take() is None and newest.decoded == 1
