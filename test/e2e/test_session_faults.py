"""Faults during a composed session on simulated time: a constraint-manager restart, a tracker dropout."""

from pathlib import Path

import numpy as np

from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"
REST_Z_M = 0.015  # the peg's origin standing on the ground


def make_graph(ros_graph, tmp_path):
    return ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, record=tmp_path / "session.mcap",
                                      experience_table=tmp_path / "experience.json"), ros_graph.context)


def peg_z_m(graph) -> float:
    return float(graph.nodes["physics"].engine.part2world("peg")[2, 3])


def test_a_constraint_manager_restart_mid_session_changes_nothing_in_the_outcome(ros_graph, tmp_path):
    graph = make_graph(ros_graph, tmp_path)
    try:
        # The peg is carried (lifted 25 mm, at the height it crosses the block); nothing captured yet.
        carried = graph.spin_until(lambda: graph.nodes["stiffness_controller"].held == "peg"
                                   and peg_z_m(graph) > REST_Z_M + 0.025, timeout_s=30.0)
        assert carried and not graph.nodes["physics"].engine.joints
        graph.restart("constraint_manager")
        graph.run()
        peg_m = graph.nodes["physics"].engine.part2world("peg")[:3, 3]
        joints = {n: j.type for n, j in graph.nodes["physics"].engine.joints.items()}
    finally:
        graph.close()
    assert np.linalg.norm(peg_m - [0.0, 0.0, 0.025]) < 1.0e-3, peg_m
    assert joints == {"block__peg": "revolute"}
    session = read_session(tmp_path / "session.mcap")
    assert session.topic_counts["/hand/pose"] == 851  # nothing lost across the restart


def test_a_tracker_dropout_releases_the_part_at_once_and_the_session_goes_on(ros_graph, tmp_path):
    graph = make_graph(ros_graph, tmp_path)
    player = graph.nodes["bag_player"]
    try:
        # Grasped and just lifted (1 mm) beside the block: released there, the peg drops back onto
        # its feet within the grasp radius of the hand (from 5 mm it topples and rolls out of reach).
        lifted = graph.spin_until(lambda: graph.nodes["stiffness_controller"].held == "peg"
                                  and peg_z_m(graph) > REST_Z_M + 0.001, timeout_s=60.0)
        assert lifted
        player.hold_inputs(1.0)  # the tracker and glove fall silent for 1 s of session time
        graph.run()
    finally:
        graph.close()
    session = read_session(tmp_path / "session.mcap")
    kinds = [(e.time_s, e.kind, e.message) for e in session.events]
    dropout = [t for t, kind, message in kinds if kind == "ungrasped" and "silent" in message]
    assert dropout, kinds
    # No stale force: after the release every wrench is zero until a new grasp. The glove stays
    # closed, so the part is grasped again when the tracker is back (after the 1 s pause).
    regrasp = [t for t, kind, _ in kinds if kind == "grasped" and t > dropout[0]]
    assert regrasp and regrasp[0] > dropout[0] + 0.1, kinds  # when the poses are back, not at once
    # (the tracker was silent for the timeout before the release: the only wrench near it is the
    # release's own zero wrench)
    after = (session.wrench_time_s > dropout[0] - 0.05) & (session.wrench_time_s < regrasp[0])
    assert np.count_nonzero(after) >= 1
    np.testing.assert_allclose(session.wrench_force_norm_n[after], 0.0, rtol=0, atol=1e-12)  # N
    # The session went on: the player finished and the physics kept publishing after the dropout.
    assert session.part_time_s[-1] > dropout[0] + 3.0
    assert session.topic_counts["/hand/pose"] == 851
