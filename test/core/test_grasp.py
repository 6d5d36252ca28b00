"""Tests of grasp hysteresis, glove units, the synthetic glove and glove files (no ROS)."""

import math

import numpy as np
import pytest

from virdas_ros.core.errors import InputError
from virdas_ros.core.grasp import (
    GraspDetector,
    SyntheticGlove,
    joint_positions_to_rad,
    load_glove_csv,
)


def test_hysteresis_needs_close_to_start_and_open_to_end() -> None:
    detector = GraspDetector(close_threshold_rad=1.0, open_threshold_rad=0.6)
    states = [detector.update(f) for f in (0.2, 0.9, 1.0, 0.8, 0.61, 0.9, 0.6, 0.95, 0.3)]
    assert states == [False, False, True, True, True, True, False, False, False]


def test_noise_around_one_threshold_does_not_chatter() -> None:
    rng = np.random.default_rng(5)
    detector = GraspDetector(close_threshold_rad=1.0, open_threshold_rad=0.6)
    flexion = 1.05 + rng.uniform(-0.2, 0.2, size=500)  # crosses 1.0 often, never 0.6
    states = [detector.update(float(f)) for f in flexion]
    changes = sum(a != b for a, b in zip(states, states[1:]))
    assert changes == 0 and states[-1] is True


def test_flexion_is_the_mean_of_chosen_joints() -> None:
    detector = GraspDetector(flexion_joints=("index_pip", "middle_pip"))
    assert detector.flexion_rad(["thumb_ip", "index_pip", "middle_pip"], [0.0, 1.0, 2.0]) == pytest.approx(1.5)
    assert GraspDetector().flexion_rad(["a", "b"], [1.0, 2.0]) == pytest.approx(1.5)
    with pytest.raises(InputError, match=r"flexion joints \['middle_pip'\] are not among"):
        GraspDetector(flexion_joints=("middle_pip",)).flexion_rad(["a"], [1.0])
    with pytest.raises(InputError, match="non-finite joint position"):
        GraspDetector().flexion_rad(["a"], [math.nan])
    with pytest.raises(InputError, match=r"shape \(2,\)"):
        GraspDetector().flexion_rad(["a", "b"], [1.0])


@pytest.mark.parametrize("close, open_, match", [
    (0.5, 0.6, "must be greater than open_threshold_rad"),
    (math.nan, 0.6, "finite"),
])
def test_bad_thresholds(close, open_, match) -> None:
    with pytest.raises(InputError, match=match):
        GraspDetector(close_threshold_rad=close, open_threshold_rad=open_)


def test_degrees_become_radians() -> None:
    np.testing.assert_allclose(joint_positions_to_rad([180.0, 90.0], "deg"), [math.pi, math.pi / 2])
    with pytest.raises(InputError, match="joint unit 'grad' unknown"):
        joint_positions_to_rad([1.0], "grad")


def test_synthetic_glove_grasps_at_t1_and_releases_at_t2() -> None:
    glove = SyntheticGlove(grasp_time_s=1.0, release_time_s=5.0)
    detector = GraspDetector(close_threshold_rad=0.9, open_threshold_rad=0.6)
    times_s = np.arange(0, 6.0, 0.01)
    states = [detector.update(float(np.mean(glove.positions_at(float(t))))) for t in times_s]
    onsets = [times_s[i] for i in range(1, len(states)) if states[i] and not states[i - 1]]
    releases = [times_s[i] for i in range(1, len(states)) if not states[i] and states[i - 1]]
    assert len(onsets) == 1 and len(releases) == 1
    assert onsets[0] == pytest.approx(1.0, abs=0.1)
    assert releases[0] == pytest.approx(5.0, abs=0.1)
    with pytest.raises(InputError, match="grasp time"):
        SyntheticGlove(grasp_time_s=3.0, release_time_s=2.0)


def test_glove_csv_round_trip_in_degrees(tmp_path) -> None:
    path = tmp_path / "glove.csv"
    path.write_text("t,Index_MCP,index_pip\n0.0,0,0\n0.1,90,45\n")
    recording = load_glove_csv(path, unit="deg")
    assert recording.joint_names == ("Index_MCP", "index_pip")
    np.testing.assert_allclose(recording.positions_at(0.05), [math.pi / 4, math.pi / 8])


def test_malformed_glove_csv_names_line(tmp_path) -> None:
    path = tmp_path / "glove.csv"
    path.write_text("t,a\n0.0,0\n0.1,x\n")
    with pytest.raises(InputError, match=r"glove\.csv:3: 'x' is not a number"):
        load_glove_csv(path)
