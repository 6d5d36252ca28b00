"""The MCAP sequence field: the publisher's counter when the recorder knows it, else the writer's own."""

from virdas_ros.bag.reader import BagReader
from virdas_ros.bag.writer import BagWriter


def test_sequence_is_the_publishers_when_given_else_numbered_per_channel(tmp_path):
    path = tmp_path / "sequence.mcap"
    with BagWriter(path) as writer:
        given = writer.add_topic("/given", "std_msgs/msg/Int64")
        own = writer.add_topic("/own", "std_msgs/msg/Int64")
        data = b"\x00\x01\x00\x00" + bytes(8)
        for time_ns, sequence in ((10, 5), (20, 7), (30, 2**32 + 3)):  # a gap, and beyond 32 bits
            writer.write(given, time_ns, data, sequence=sequence)
        for time_ns in (11, 21, 31):
            writer.write(own, time_ns, data, sequence=None)
    messages = list(BagReader(path).messages())
    assert [m.sequence for m in messages if m.topic == "/given"] == [5, 7, 3]
    assert [m.sequence for m in messages if m.topic == "/own"] == [1, 2, 3]
