"""The same recording in geometric mode: the peg follows the hand, no dynamics, the insert captured."""

from pathlib import Path

import numpy as np

from virdas_ros.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"


def test_in_geometric_mode_the_peg_follows_the_hand_over_the_hole_and_the_insert_is_captured(ros_graph, tmp_path):
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, mode="geometric", record=tmp_path / "session.mcap",
                                       experience_table=tmp_path / "experience.json"), ros_graph.context)
    try:
        graph.run()
    finally:
        graph.close()
    session = read_session(tmp_path / "session.mcap")
    events = session.events
    grasp_s = next(e.time_s for e in events if e.kind == "grasped")
    capture = next(e for e in events if e.kind == "captured")
    assert capture.constraints == ["peg_insert"]
    # Carried in free space (grasp to capture) the peg was lifted with the hand (to 55 mm, 40 mm
    # up) and brought over the hole; lag under load is allowed for, an offset is not.
    peg = session.part_positions_m["peg"]
    carried = (session.part_time_s > grasp_s) & (session.part_time_s < capture.time_s)
    assert carried.sum() > 100
    assert abs(peg[carried][:, 2].max() - session.hand_positions_m[:, 2].max()) < 2e-3
    # No dynamics: the peg never fell, and it ends on the hole's axis, in its cylindrical joint.
    assert peg[:, 2].min() > 0.0149
    assert np.hypot(*peg[-1, :2]) < 1e-4
    # The insert's cylindrical joint forms first; whether the seat's revolute one follows depends
    # on how far the peg has crept down the axis by the release (README, known limitations).
    assert next(e.joint_type for e in events if e.kind == "joint_formed") == "cylindrical"
    assert session.joint_timeline[-1][1] in ([("block__peg", "cylindrical")], [("block__peg", "revolute")])
