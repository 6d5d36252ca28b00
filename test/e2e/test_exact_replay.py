"""Exact replay: re-simulating a recorded session in lockstep gives the same trajectories every run."""

from pathlib import Path


from virdas_ros.cli.replay import compare_part_states, part_state_series, resimulate
from virdas_ros.session.graph import ComposedGraph, GraphOptions

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"


def test_two_resimulations_of_a_session_are_bitwise_identical(ros_graph, tmp_path):
    session = tmp_path / "session.mcap"
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, record=session, duration_s=5.0,
                                       experience_table=tmp_path / "experience.json"), ros_graph.context)
    try:
        graph.run()
    finally:
        graph.close()

    runs = [tmp_path / "resim_a.mcap", tmp_path / "resim_b.mcap"]
    for output in runs:
        resimulate(session, SCENE, output, context=ros_graph.context)
    first, second = part_state_series(runs[0]), part_state_series(runs[1])
    # Both runs publish the same stamps (a 10 ms grid from the first recorded input) up to where
    # the shorter one stopped (a run ends when its player's clock does, give or take a tick) ...
    end = min(max(first), max(second))
    first = {stamp: poses for stamp, poses in first.items() if stamp <= end}
    second = {stamp: poses for stamp, poses in second.items() if stamp <= end}
    assert len(first) > 300 and sorted(first) == sorted(second)
    # ... and the same poses, to the last bit.
    assert all(first[stamp] == second[stamp] for stamp in first)
    assert compare_part_states(runs[0], runs[1])["max_m"] == 0.0
    peg_moved_m = abs(first[max(first)]["peg"][2] - first[min(first)]["peg"][2])
    assert peg_moved_m > 0.02  # the recorded wrenches did lift the peg: the replay is not a still life
