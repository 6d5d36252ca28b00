"""The session report's clock and real-time factor, from a recording written here (no graph)."""

from pathlib import Path

import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from virdas_msgs.msg import AssemblyEvent, PartState, PartStateArray
from virdas_ros.bag.writer import BagWriter
from virdas_ros.report.session import read_session
from virdas_ros.report.writer import write_report
from virdas_ros.ros.conversions import seconds_to_time

START_NS = 1_700_000_000_000_000_000


def record(path: Path, simulated_per_wall: float, with_clock: bool) -> None:
    """Part states every 10 ms of log time whose stamps advance ``simulated_per_wall`` as fast, and one
    BEHIND_REAL_TIME event."""
    with BagWriter(path) as writer:
        states = writer.add_topic("/parts/states", "virdas_msgs/msg/PartStateArray")
        events = writer.add_topic("/assembly/events", "virdas_msgs/msg/AssemblyEvent")
        clock = writer.add_topic("/clock", "rosgraph_msgs/msg/Clock") if with_clock else None
        for k in range(201):
            message = PartStateArray(parts=[PartState(name="peg")])
            message.header.stamp = seconds_to_time(5.0 + 0.01 * k * simulated_per_wall)
            writer.write(states, START_NS + k * 10_000_000, serialize_message(message))
            if clock is not None:
                writer.write(clock, START_NS + k * 10_000_000, serialize_message(Clock(clock=message.header.stamp)))
        event = AssemblyEvent(kind=AssemblyEvent.KIND_BEHIND_REAL_TIME, source="physics", value=simulated_per_wall,
                              message="physics cannot keep real time")
        writer.write(events, START_NS + 1_000_000_000, serialize_message(event))


@pytest.mark.parametrize("factor, with_clock", [(0.6, False), (1.0, True)])
def test_the_report_states_the_clock_and_the_real_time_factor_of_the_part_states(tmp_path, factor, with_clock):
    record(tmp_path / "s.mcap", factor, with_clock)
    session = read_session(tmp_path / "s.mcap")
    assert session.real_time_factor == pytest.approx(factor, rel=1e-6)
    assert session.clock == ("simulated (/clock)" if with_clock else "wall clock")
    assert [e.kind for e in session.events] == ["behind_real_time"]
    text = write_report(session, tmp_path / "report").read_text(encoding="utf-8")
    assert f"Clock: {session.clock}. Real-time factor reached: {factor:.3f}" in text
    assert f"down to {factor:.2f}" in text
