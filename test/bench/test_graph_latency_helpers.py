"""The measurement helpers of bench/graph_latency.py: percentile tables, stamp matching (pure, no ROS, no timing)."""

import math

import numpy as np
import pytest


def test_stamps_round_trip_through_sec_and_nanosec(gl):
    for time_ns in (0, 1, 999_999_999, 1_000_000_000, 1_765_000_000_123_456_789):
        sec, nanosec = gl.ns_to_stamp(time_ns)
        assert 0 <= nanosec < 1_000_000_000
        assert gl.stamp_to_ns(sec, nanosec) == time_ns


def test_latency_table_gives_percentiles_in_ms(gl):
    latencies_ns = np.arange(1, 101) * 1_000_000  # 1 .. 100 ms
    table = gl.latency_table(latencies_ns)
    assert table["count"] == 100
    assert table["p50_ms"] == pytest.approx(50.5)
    assert table["p99_ms"] == pytest.approx(99.01)
    assert table["max_ms"] == pytest.approx(100.0)
    assert table["mean_ms"] == pytest.approx(50.5)


def test_latency_table_of_nothing_is_nan_and_non_finite_input_is_refused(gl):
    empty = gl.latency_table([])
    assert empty["count"] == 0 and math.isnan(empty["p99_ms"])
    with pytest.raises(ValueError, match="finite"):
        gl.latency_table([1.0, math.inf])


def test_match_by_stamp_counts_missing_unexpected_and_duplicates(gl):
    sent = np.array([100, 200, 300, 400])
    received = np.array([[300, 350], [100, 160], [100, 170], [999, 1000]])  # 200 and 400 lost, 100 twice
    match = gl.match_by_stamp(sent, received)
    assert match.sent_stamps_ns.tolist() == [100, 300]
    assert match.latencies_ns.tolist() == [60, 50]  # the first receipt of 100 counts
    assert (match.missing, match.unexpected, match.duplicates) == (2, 1, 1)


def test_match_by_stamp_refuses_repeated_sent_stamps(gl):
    with pytest.raises(ValueError, match="distinct"):
        gl.match_by_stamp([1, 1], np.zeros((0, 2)))


def test_first_at_or_after_finds_the_state_that_follows_each_wrench(gl):
    state_publish_ns = np.array([10, 20, 30])
    wrench_receive_ns = np.array([5, 10, 11, 30, 31])
    assert gl.first_at_or_after(wrench_receive_ns, state_publish_ns).tolist() == [0, 0, 1, 2, 3]
    with pytest.raises(ValueError, match="sorted"):
        gl.first_at_or_after([1], [3, 2])


def test_loss_and_window(gl):
    assert gl.loss_counts(1000, 990) == {"sent": 1000, "received": 990, "lost": 10, "lost_percent": 1.0}
    assert math.isnan(gl.loss_counts(0, 0)["lost_percent"])
    assert gl.in_window([0, 5, 10], 5, 10).tolist() == [False, True, False]


def test_markdown_table_formats_floats_and_nan(gl):
    text = gl.markdown_table(["a", "b"], [[1, 0.12345], ["x", math.nan]])
    assert text.splitlines() == ["| a | b |", "|---|---|", "| 1 | 0.123 |", "| x | - |"]


def test_cdf_points_are_monotonic_and_end_at_the_max(gl):
    rng = np.random.default_rng(8)
    points = gl.cdf_points(rng.exponential(1e6, size=500))
    assert len(points) == len(gl.CDF_PERCENTS)
    assert np.all(np.diff(points) >= 0)
    assert gl.cdf_points([]) == []


def test_the_hand_input_at_the_physics_is_the_first_of_the_pose_that_moved_the_spring_and_its_spring(gl, tmp_path):
    """Records of three poses 10 ms apart: the first two moved the held spring at the physics (0.4 ms after they were
    sent) before their springs came (1.5 ms); the third only came as a spring. The hand input is the earlier of the
    two, and the state that answers is the first published after it."""
    ms = 1_000_000
    sent = np.array([100 * ms, 110 * ms, 120 * ms], dtype=np.int64)
    np.savez(tmp_path / "driver.npz", stamps=sent, late=0)
    pose_moved = np.array([[sent[0], sent[0] + 0.4 * ms], [sent[1], sent[1] + 0.4 * ms]], dtype=np.int64)
    springs = np.array([[s, s + 1.5 * ms] for s in sent], dtype=np.int64)
    # states published 0.5 ms after each pose moved the spring, and 0.3 ms after the third spring
    states = np.array([[1, sent[0] + 0.9 * ms], [2, sent[1] + 0.9 * ms], [3, sent[2] + 1.8 * ms]], dtype=np.int64)
    np.savez(tmp_path / "physics.npz", wrench=np.zeros((0, 2), dtype=np.int64), spring=springs, pose_moved=pose_moved,
             state=states, tick=np.array([[0, 300_000, 10, 0]], dtype=np.int64), steps_behind=0)
    controller = np.array([[s, s + 0.6 * ms] for s in sent], dtype=np.int64)
    np.savez(tmp_path / "stiffness_controller.npz", pose=controller, pose_cost=np.array([500_000] * 3),
             wrench=controller + [0, 0.3 * ms], spring=controller + [0, 0.2 * ms])
    probe_states = states + [0, 0.1 * ms]
    result = gl.analyse(tmp_path, controller + [0, ms], probe_states, 90 * ms, 130 * ms)
    latency = result["latency"]
    assert latency["pose_to_wrench_at_physics"]["p50_ms"] == pytest.approx(0.4)
    assert latency["pose_to_wrench_at_physics"]["max_ms"] == pytest.approx(1.5)
    assert latency["pose_to_state_received"]["max_ms"] == pytest.approx(1.9)
    assert latency["pose_to_state_received"]["p50_ms"] == pytest.approx(1.0)
    assert result["poses_moving_the_spring_percent"] == pytest.approx(200.0 / 3.0)


def test_the_bare_hop_paragraph_gives_each_measurement_and_nothing_without_them(gl):
    assert gl._bare_hop_text({}) == []
    hop = {"p50_ms": 0.87, "p99_ms": 1.34, "max_ms": 3.87}
    text = " ".join(gl._bare_hop_text({"bare_hop": {"before": hop, "after": {**hop, "p99_ms": 2.73}}}))
    assert "before the cases p50 0.87 / p99 1.34 / max 3.87 ms" in text
    assert "after the cases p50 0.87 / p99 2.73" in text
