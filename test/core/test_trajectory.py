"""Tests of trajectory files, interpolation, synthetic motions and unit/axis conversion (no ROS)."""

import math

import numpy as np
import pytest

from virdas_ros.core.errors import InputError
from virdas_ros.core.trajectory import (
    ApproachInsertMotion,
    CircleMotion,
    FrameConversion,
    Trajectory,
    load_trajectory,
    matrix_to_quaternion,
    motion_time_s,
    quaternion_multiply,
    recorded_time_s,
    quaternion_to_matrix,
    sample_motion,
    save_csv,
    save_tum,
    slerp,
)


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_tum_and_csv_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(1)
    original = Trajectory(np.arange(20) * 0.01 + 1700000000.0, rng.normal(size=(20, 3)), random_quaternions(rng, 20))
    for name, save in (("t.tum", save_tum), ("t.txt", save_tum), ("t.csv", save_csv)):
        save(tmp_path / name, original)
        loaded = load_trajectory(tmp_path / name)
        np.testing.assert_allclose(loaded.times_s, original.times_s, atol=1e-6)
        np.testing.assert_allclose(loaded.positions_m, original.positions_m, atol=1e-8)
        np.testing.assert_allclose(loaded.quaternions_xyzw, original.quaternions_xyzw, atol=1e-8)


def test_csv_accepts_aliases_nanosecond_time_and_extra_columns(tmp_path) -> None:
    path = tmp_path / "mocap.csv"
    path.write_text("Frame,time_ns,pos_x,pos_y,pos_z,rot_x,rot_y,rot_z,rot_w\n"
                    "1,1000000000,0.1,0.2,0.3,0,0,0,1\n"
                    "2,1010000000,0.2,0.2,0.3,0,0,0,1\n")
    trajectory = load_trajectory(path)
    np.testing.assert_allclose(trajectory.times_s, [1.0, 1.01])
    np.testing.assert_allclose(trajectory.positions_m[1], [0.2, 0.2, 0.3])


@pytest.mark.parametrize("text, match", [
    ("0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n", r"bad\.tum:2: expected 8 numbers .* got 7 fields"),
    ("# header\n0 0 0 0 0 0 0 1\n0.1 0 0 zero 0 0 0 1\n", r"bad\.tum:3: 'zero' is not a number"),
    ("0 0 0 0 0 0 0 1\n0 0 0 0 0 0 0 1\n", r"bad\.tum:2: time 0\.0 is not after"),
    ("0 0 0 0 0 0 0 2\n", r"bad\.tum:1: quaternion .* norm 2"),
    ("0 nan 0 0 0 0 0 1\n", r"bad\.tum:1: non-finite value"),
    ("# only a comment\n", r"bad\.tum: no samples"),
])
def test_malformed_tum_names_file_and_line(tmp_path, text, match) -> None:
    path = tmp_path / "bad.tum"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        load_trajectory(path)


@pytest.mark.parametrize("text, match", [
    ("0,0,0,0,0,0,0,1\n", r"bad\.csv:1: CSV trajectory needs a header"),
    ("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n1,0,0\n", r"bad\.csv:3: expected 8 comma-separated values"),
    ("t,x,y,qx,qy,qz,qw\n0,0,0,0,0,0,1\n", r"bad\.csv: no position columns"),
    ("x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n", r"bad\.csv: no time column"),
])
def test_malformed_csv_names_file_and_line(tmp_path, text, match) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        load_trajectory(path)


def test_missing_file_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        load_trajectory(tmp_path / "none.tum")


def test_interpolation_is_linear_in_position_and_slerp_in_orientation() -> None:
    half_turn_z = [0.0, 0.0, 1.0, 0.0]
    trajectory = Trajectory([0.0, 2.0], [[0, 0, 0], [2, 4, 6]], [[0, 0, 0, 1], half_turn_z])
    position_m, quaternion = trajectory.pose_at(1.0)
    np.testing.assert_allclose(position_m, [1, 2, 3])
    np.testing.assert_allclose(quaternion, [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)], atol=1e-12)
    np.testing.assert_allclose(trajectory.pose_at(-5.0)[0], [0, 0, 0])  # held before the start
    np.testing.assert_allclose(trajectory.pose_at(9.0)[0], [2, 4, 6])  # and after the end


def test_slerp_stays_unit_and_hits_endpoints_for_random_rotations() -> None:
    rng = np.random.default_rng(7)
    q0, q1 = random_quaternions(rng, 200), random_quaternions(rng, 200)
    for fraction in (0.0, 0.3, 1.0):
        q = slerp(q0, q1, np.full(200, fraction))
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    np.testing.assert_allclose(np.abs(np.sum(slerp(q0, q1, np.zeros(200)) * q0, axis=1)), 1.0)
    np.testing.assert_allclose(np.abs(np.sum(slerp(q0, q1, np.ones(200)) * q1, axis=1)), 1.0)


def test_quaternion_matrix_round_trip_for_random_rotations() -> None:
    rng = np.random.default_rng(3)
    for q in random_quaternions(rng, 100):
        back = matrix_to_quaternion(quaternion_to_matrix(q))
        assert abs(abs(np.dot(back, q)) - 1.0) < 1e-9


def test_millimetres_y_up_become_metres_z_up() -> None:
    conversion = FrameConversion.from_names(position_unit="mm", axis_convention="y_up")
    # 100 mm up in a y-up device frame is 0.1 m up in z; device +z (towards viewer) is -y.
    position_m, quaternion = conversion.apply([0.0, 100.0, 0.0], [0, 0, 0, 1])
    np.testing.assert_allclose(position_m, [0.0, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(quaternion, [0, 0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(conversion.apply([0.0, 0.0, 10.0], [0, 0, 0, 1])[0], [0.0, -0.01, 0.0], atol=1e-12)
    # A rotation about the device's up axis (y) becomes a rotation about z.
    about_y = [0.0, math.sin(0.25), 0.0, math.cos(0.25)]
    np.testing.assert_allclose(conversion.apply([0, 0, 0], about_y)[1], [0, 0, math.sin(0.25), math.cos(0.25)], atol=1e-12)


def test_conversion_preserves_rotation_composition() -> None:
    rng = np.random.default_rng(11)
    conversion = FrameConversion.from_names(axis_convention="y_up")
    a, b = random_quaternions(rng, 50), random_quaternions(rng, 50)
    _, converted_product = conversion.apply(np.zeros((50, 3)), quaternion_multiply(a, b))
    _, ca = conversion.apply(np.zeros((50, 3)), a)
    _, cb = conversion.apply(np.zeros((50, 3)), b)
    np.testing.assert_allclose(np.abs(np.sum(converted_product * quaternion_multiply(ca, cb), axis=1)), 1.0)


@pytest.mark.parametrize("kwargs, match", [
    ({"position_unit": "inch"}, "position unit 'inch' unknown"),
    ({"axis_convention": "x_up"}, "axis convention 'x_up' unknown"),
    ({"axis_matrix": [1, 0, 0, 0, 1, 0, 0, 0, -1]}, "proper rotation"),
    ({"axis_matrix": [1, 0, 0]}, "9 values"),
    ({"position_scale": -1.0}, "finite and > 0"),
])
def test_bad_conversion_parameters(kwargs, match) -> None:
    with pytest.raises(InputError, match=match):
        FrameConversion.from_names(**kwargs)


def test_conversion_rejects_nan_pose() -> None:
    with pytest.raises(InputError, match="non-finite pose"):
        FrameConversion().apply([math.nan, 0, 0], [0, 0, 0, 1])


def test_approach_insert_goes_from_above_down_to_the_hole_smoothly() -> None:
    motion = ApproachInsertMotion()
    np.testing.assert_allclose(motion.pose_at(0.0)[0], [0, 0, 0.10])
    np.testing.assert_allclose(motion.pose_at(1.5)[0], [0, 0, 0.10])
    np.testing.assert_allclose(motion.pose_at(4.5)[0], [0, 0, 0.02])
    np.testing.assert_allclose(motion.pose_at(6.0)[0], [0, 0, 0.02])
    trajectory = sample_motion(motion, 100.0)
    assert len(trajectory) == 601
    z_m = trajectory.positions_m[:, 2]
    assert np.all(np.diff(z_m) <= 1e-12)  # monotonic descent along -z
    speed_m_per_s = np.abs(np.diff(z_m)) * 100.0
    assert speed_m_per_s.max() == pytest.approx(1.875 * 0.08 / 3.0, rel=1e-2)  # min-jerk peak speed
    np.testing.assert_allclose(trajectory.positions_m[:, :2], 0.0, rtol=0, atol=1e-12)


def test_approach_insert_is_parametric_and_validated() -> None:
    motion = ApproachInsertMotion(start_m=(0.1, 0, 0.2), end_m=(0.1, 0, 0.05), move_start_s=0.0,
                                  move_duration_s=2.0, total_duration_s=2.0)
    np.testing.assert_allclose(motion.pose_at(1.0)[0], [0.1, 0, 0.125])
    with pytest.raises(InputError, match="total_duration_s"):
        ApproachInsertMotion(move_duration_s=10.0)
    with pytest.raises(InputError, match="start_m must be 3 finite numbers"):
        ApproachInsertMotion(start_m=(0.0, math.nan, 0.1))


def test_circle_keeps_radius_and_period() -> None:
    motion = CircleMotion(center_m=(0.0, 0.0, 0.1), radius_m=0.05, period_s=2.0)
    for t in np.linspace(0, 2, 17):
        position_m, quaternion = motion.pose_at(float(t))
        assert np.linalg.norm(position_m[:2]) == pytest.approx(0.05)
        assert np.linalg.norm(quaternion) == pytest.approx(1.0)
    np.testing.assert_allclose(motion.pose_at(0.0)[0], motion.pose_at(2.0)[0], atol=1e-12)


def test_motion_time_loops_or_holds() -> None:
    assert motion_time_s(7.0, 3.0, loop=True) == pytest.approx(1.0)
    assert motion_time_s(7.0, 3.0, loop=False) == pytest.approx(3.0, rel=1e-12)
    assert motion_time_s(-1.0, 3.0, loop=True) == pytest.approx(0.0, abs=1e-12)


def test_recorded_time_counts_the_laps_of_a_looped_recording() -> None:
    # a recording from 100 s to 103 s: 7 s after the start is 1 s into its third lap
    assert recorded_time_s(100.0, 7.0, 3.0, loop=True) == pytest.approx(100.0 + 2 * 3.0 + 1.0)
    assert recorded_time_s(100.0, 7.0, 3.0, loop=False) == pytest.approx(103.0)
    assert recorded_time_s(100.0, 2.0, 0.0, loop=True) == pytest.approx(100.0)


def test_trajectory_validates_shapes() -> None:
    with pytest.raises(InputError, match=r"positions_m must have shape \(2, 3\)"):
        Trajectory([0.0, 1.0], np.zeros((2, 2)), np.tile([0, 0, 0, 1.0], (2, 1)))
    with pytest.raises(InputError, match="strictly increasing"):
        Trajectory([1.0, 0.0], np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)))


def test_file_times_are_kept_exactly_in_nanoseconds(tmp_path) -> None:
    tum = tmp_path / "epoch.tum"
    tum.write_text("1700000000.000000001 0 0 0 0 0 0 1\n1700000000.01 0 0 0 0 0 0 1\n")
    assert load_trajectory(tum).times_ns.tolist() == [1_700_000_000_000_000_001, 1_700_000_000_010_000_000]
    csv = tmp_path / "epoch.csv"
    csv.write_text("time_ns,x,y,z,qx,qy,qz,qw\n1700000000000000001,0,0,0,0,0,0,1\n")
    assert load_trajectory(csv).times_ns.tolist() == [1_700_000_000_000_000_001]
