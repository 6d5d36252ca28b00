"""Whether two parts can ever touch, from their reaches (core.reach)."""

from __future__ import annotations

import numpy as np

from virdas_ros.core.reach import Reach, can_touch

CUBE = np.array([[x, y, z] for x in (-0.02, 0.02) for y in (-0.02, 0.02) for z in (-0.02, 0.02)])


def test_parallel_rails_apart_never_meet_and_close_ones_may():
    a = Reach(CUBE, np.array([1.0, 0.0, 0.0]), -np.inf, np.inf)
    assert not can_touch(a, Reach(CUBE + [0.0, 0.05, 0.0], np.array([1.0, 0.0, 0.0]), -np.inf, np.inf), 1e-3)
    assert can_touch(a, Reach(CUBE + [0.0, 0.0405, 0.0], np.array([1.0, 0.0, 0.0]), -np.inf, np.inf), 1e-3)


def test_crossing_rails_meet_unless_the_strokes_keep_them_apart():
    a = Reach(CUBE, np.array([1.0, 0.0, 0.0]), -np.inf, np.inf)
    crossing = Reach(CUBE + [0.3, 0.3, 0.0], np.array([0.0, 1.0, 0.0]), -np.inf, np.inf)
    assert can_touch(a, crossing, 1e-3)
    short = Reach(CUBE + [0.3, 0.3, 0.0], np.array([0.0, 1.0, 0.0]), -0.1, 0.1)
    assert not can_touch(a, short, 1e-3)
    assert not can_touch(Reach(CUBE + [0.0, 0.0, 0.1], np.array([1.0, 0.0, 0.0]), -np.inf, np.inf), crossing, 1e-3)


def test_a_ball_around_a_hinge_against_a_fixed_part():
    hinge = Reach.ball([0.0, 0.0, 0.0], 0.05)
    assert can_touch(hinge, Reach(CUBE + [0.06, 0.0, 0.0]), 1e-3)
    assert not can_touch(hinge, Reach(CUBE + [0.1, 0.0, 0.0]), 1e-3)
