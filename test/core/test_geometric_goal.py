"""Geometric mode's goal from a hand wrench, and a part's first-order step toward it."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.geometric_goal import approach_fraction, step_toward, wrench_goal


def com_pose(position_m, rotation: Rotation) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation.as_matrix()
    pose[:3, 3] = position_m
    return pose


def test_the_goal_is_the_grasp_pose_moved_by_f_over_cf_and_turned_by_tau_over_cs_in_the_scene_frame():
    grasp = com_pose([0.1, 0.2, 0.3], Rotation.from_euler("z", 90, degrees=True))
    goal_m, goal_rotation = wrench_goal(grasp, np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.5]), 100.0, 1.0)
    # 1 N along the scene's x at 100 N/m: 10 mm from the grasp pose (the part's yaw does not turn it)
    np.testing.assert_allclose(goal_m, [0.11, 0.2, 0.3], rtol=0, atol=1e-12)
    # 0.5 N m about z at 1 N m/rad: the grasp orientation turned 0.5 rad more about z
    expected = Rotation.from_euler("z", 90, degrees=True) * Rotation.from_euler("z", 0.5)
    assert (goal_rotation * expected.inv()).magnitude() == pytest.approx(0.0, abs=1e-12)


def test_the_approach_fraction_is_the_step_over_the_time_constant_at_most_all_the_way():
    assert approach_fraction(1e-3, 0.05) == pytest.approx(0.02, rel=1e-12)
    assert approach_fraction(0.1, 0.05) == 1.0


@pytest.mark.parametrize("fraction", [1.0, 0.25])
def test_a_step_covers_its_fraction_of_the_way_to_the_goal(fraction):
    now = com_pose([0.0, 0.0, 0.1], Rotation.from_euler("x", 0.2))
    goal_m, goal_rotation = np.array([0.04, -0.02, 0.1]), Rotation.from_euler("xz", [0.2, 0.4])
    translation_m, rotation_rad = step_toward(now, goal_m, goal_rotation, fraction)
    np.testing.assert_allclose(translation_m, fraction * np.array([0.04, -0.02, 0.0]), rtol=0, atol=1e-12)
    to_goal = goal_rotation * Rotation.from_matrix(now[:3, :3]).inv()
    np.testing.assert_allclose(rotation_rad, fraction * to_goal.as_rotvec(), rtol=0, atol=1e-12)
    if fraction == 1.0:  # all the way: the rotation applied to the pose now is the goal's
        reached = Rotation.from_rotvec(rotation_rad) * Rotation.from_matrix(now[:3, :3])
        assert (reached * goal_rotation.inv()).magnitude() == pytest.approx(0.0, abs=1e-12)
