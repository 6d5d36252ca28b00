"""The spring evaluated in the physics, judged from composed recordings: the peg session and a hand-held trajectory.

Figures read from the recording with rosbags (bench/spring_sessions.py's session_metrics): the held
part's displacement against the hand's in free space, its sag at rest, the band and clamp shares
of the stiffness states, rollbacks.
"""

import importlib.util
import sys
from pathlib import Path

import pytest

from virdas_ros.session.graph import ComposedGraph, GraphOptions

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"


def bench_module():
    sys.path.insert(0, str(REPOSITORY / "bench"))
    spec = importlib.util.spec_from_file_location("spring_sessions", REPOSITORY / "bench" / "spring_sessions.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def run(ros_graph, tmp_path, bag: Path, **options) -> Path:
    record = tmp_path / "session.mcap"
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=bag, record=record, experience_table=tmp_path / "table.json",
                                       **options), ros_graph.context)
    try:
        graph.run()
    finally:
        graph.close()
    return record


def test_the_held_peg_follows_the_hand_and_the_tuning_not_the_clamp_sets_its_stiffness(ros_graph, tmp_path):
    metrics = bench_module().session_metrics("peg_in_hole", run(ros_graph, tmp_path, REPOSITORY / "bags" / "peg_in_hole.mcap"))
    follow = metrics["follow"]
    assert metrics["rollbacks"] == 0
    assert follow["rms_m"] < 0.5e-3, follow
    assert follow["lag_s"] <= 0.020, follow
    assert metrics["rest_samples"] > 50 and metrics["sag_at_rest_m"] < 1.0e-3, metrics
    assert metrics["band_share"] >= 0.8, metrics
    assert metrics["clamp_share"] <= 0.1, metrics
    assert metrics["cf_free_n_per_m"] > 0.0


def test_a_hand_held_trajectory_is_followed_within_2_mm_in_the_band(ros_graph, tmp_path):
    bag = REPOSITORY / "test" / "fixtures" / "hand_held_peg.mcap"
    if not bag.exists():
        pytest.fail(f"{bag} missing: make it with tools/make_hand_held_fixture.py and virdas bag import")
    metrics = bench_module().session_metrics("hand_held", run(ros_graph, tmp_path, bag))
    assert metrics["rollbacks"] == 0
    assert metrics["held_free_s"] > 15.0, metrics
    assert metrics["follow"]["rms_m"] < 2.0e-3, metrics["follow"]
    assert metrics["band_share"] >= 0.8, metrics
