"""Follow metrics of a held part against the hand, on synthetic displacements with known error and lag."""

import numpy as np
import pytest

from virdas_ros.report.follow import follow_metrics


def hand_path(t_s: np.ndarray) -> np.ndarray:
    return np.stack([0.05 * np.sin(t_s), 0.02 * t_s, 0.01 * np.cos(2.0 * t_s)], axis=1)


def test_a_part_that_trails_the_hand_by_40_ms_has_that_lag_and_no_error_at_it():
    hand_t = np.arange(0.0, 5.0, 0.01)
    part_t = np.arange(0.5, 4.5, 0.01)
    offset_m = np.array([0.3, -0.2, 0.1])  # the part's centre of mass is elsewhere; displacements are compared
    part_com = hand_path(part_t - 0.040) + offset_m
    metrics = follow_metrics(hand_t, hand_path(hand_t), part_t, part_com, 0.5, 4.5)
    assert metrics.lag_s == pytest.approx(0.040, abs=1e-9)
    # At lag 0 the error is the hand's displacement over 40 ms, less the part's head start (~40 ms of motion).
    assert metrics.rms_m > 1e-3
    assert metrics.rms_at_lag_m < 1e-4  # the hand interpolated at 5 ms-grid lags, sampled at 10 ms
    assert metrics.samples == part_t.size


def test_a_part_that_moves_with_the_hand_has_no_error_and_no_lag():
    t_s = np.arange(0.0, 2.0, 0.01)
    metrics = follow_metrics(t_s, hand_path(t_s), t_s, hand_path(t_s) + 1.0, 0.2, 1.8)
    assert metrics.rms_m == pytest.approx(0.0, abs=1e-12) and metrics.max_m == pytest.approx(0.0, abs=1e-12)
    assert metrics.lag_s == pytest.approx(0.0, abs=1e-12)


def test_too_few_samples_give_nan_not_an_error():
    t_s = np.arange(0.0, 1.0, 0.1)
    metrics = follow_metrics(t_s, hand_path(t_s), t_s, hand_path(t_s), 5.0, 6.0)
    assert metrics.samples == 0 and np.isnan(metrics.rms_m)
