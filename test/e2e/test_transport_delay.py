"""Transport delay on the hand poses: the spring evaluated in the physics stays stable and the peg still gets seated.

The delaying relay is the recording itself: a copy of bags/peg_in_hole.mcap whose hand poses are
logged (so played, on simulated time) 50 or 100 ms after their stamps, as a relay holding each pose
that long would deliver them. The stiffness controller then acts on a hand pose 50 or 100 ms late,
with the part states of the time it arrives, and its spring reaches the physics that late.
"""

from pathlib import Path

import numpy as np
import pytest

from virdas_ros.bag.reader import BagReader
from virdas_ros.bag.recover import _copy_channel
from virdas_ros.bag.writer import BagWriter
from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"
SEATED_PEG_POSITION_M = np.array([0.0, 0.0, 0.025])


def delayed_copy(source: Path, output: Path, delay_s: float, topic: str = "/hand/pose") -> Path:
    """``source`` with ``topic``'s messages logged ``delay_s`` later (stamps unchanged)."""
    reader = BagReader(source)
    messages = sorted(((m.log_time_ns + (int(round(delay_s * 1e9)) if reader.channels[m.channel_id].topic == topic else 0),
                        m.channel_id, m.data, m.publish_time_ns) for m in reader.messages()), key=lambda m: m[0])
    channel_map: dict[int, int] = {}
    with BagWriter(output, overwrite=True, flush_period_s=1e9) as writer:
        for channel_id in sorted(reader.channels):
            channel_map[channel_id] = _copy_channel(reader, writer, channel_id)
        for log_time_ns, channel_id, data, publish_time_ns in messages:
            writer.write(channel_map[channel_id], log_time_ns, data, publish_time_ns)
    return output


@pytest.mark.parametrize("delay_s", [0.05, 0.1])
def test_the_peg_is_seated_with_the_hand_poses_delayed(ros_graph, tmp_path, delay_s):
    bag = delayed_copy(BAG, tmp_path / "delayed.mcap", delay_s)
    record = tmp_path / "session.mcap"
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=bag, record=record, experience_table=tmp_path / "table.json"),
                          ros_graph.context)
    try:
        graph.run()
        peg2world = graph.nodes["physics"].engine.part2world("peg")
    finally:
        graph.close()
    session = read_session(record)
    kinds = [e.kind for e in session.events]
    assert "rollback" not in kinds
    assert "grasped" in kinds and "ungrasped" in kinds
    # stable and at its target: seated in the hole within the capture distance
    assert np.linalg.norm(peg2world[:3, 3] - SEATED_PEG_POSITION_M) < 1.0e-3, peg2world[:3, 3]
