"""Interference events of a geometric step: one per contact episode, with the depth of the pose the hand asks for."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.physics.interference_report import InterferenceReport


class BlockingEngine:
    """An engine that says what its last step stopped, and how deep a pose would go."""

    def __init__(self) -> None:
        self.time = 0.0
        self.stopped: dict[str, dict[str, float]] = {}
        self.asked: list[tuple[str, np.ndarray]] = []

    def blocked(self):
        return self.stopped

    def penetration(self, part, com_position_m, com_quat_xyzw):
        self.asked.append((part, np.asarray(com_position_m)))
        return {"block": 0.004}


def test_an_episode_is_reported_once_with_the_depth_of_the_hand_s_target():
    engine, report = BlockingEngine(), InterferenceReport(gap_s=0.1)
    targets = {"peg": (np.array([0.0, 0.0, -0.004]), Rotation.identity())}
    engine.stopped = {"peg": {"block": 1e-5}}
    (start,) = report.update(engine, targets)
    assert (start.part, start.other) == ("peg", "block") and start.depth_m == pytest.approx(0.004)
    np.testing.assert_allclose(engine.asked[0][1], [0.0, 0.0, -0.004], rtol=0, atol=0)
    for k in range(1, 5):  # the hand keeps pushing: the same episode
        engine.time = 0.01 * k
        assert report.update(engine, targets) == []
    engine.time, engine.stopped = 0.5, {}
    assert report.update(engine, targets) == []
    engine.time, engine.stopped = 0.7, {"peg": {"block": 2e-5}}  # blocked again after the gap: a new episode
    assert len(report.update(engine, targets)) == 1


def test_without_a_target_the_depth_is_the_stopped_step_s_and_an_engine_without_interference_reports_none():
    engine, report = BlockingEngine(), InterferenceReport()
    engine.stopped = {"peg": {"world": 3e-5}}
    (start,) = report.update(engine, {})
    assert start.other == "world" and start.depth_m == pytest.approx(3e-5) and engine.asked == []
    assert InterferenceReport().update(object(), {}) == []
