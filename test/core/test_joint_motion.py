"""A joint given in its parent's frame, put in the scene frame at the parent's pose now."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.joint_motion import JointGeometry, joint_in_world


def hinge(**overrides) -> JointGeometry:
    fields = dict(name="post__door", type="revolute", parent="post", child="door",
                  axis_point_parent_m=np.array([0.1, 0.0, 0.0]), axis_direction_parent=np.array([0.0, 0.0, 1.0]),
                  plane_point_parent_m=np.zeros(3), plane_normal_parent=np.zeros(3), center_parent_m=np.zeros(3))
    return JointGeometry(**{**fields, **overrides})


def test_points_are_moved_and_directions_turned_with_the_parent():
    parent2world = np.eye(4)
    parent2world[:3, :3] = Rotation.from_euler("x", 90.0, degrees=True).as_matrix()
    parent2world[:3, 3] = [1.0, 2.0, 3.0]
    joint = joint_in_world(hinge(), parent2world)
    np.testing.assert_allclose(joint.axis_point_m, [1.1, 2.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(joint.axis_direction, [0.0, -1.0, 0.0], atol=1e-12)


def test_a_world_parent_keeps_the_geometry_and_the_ranges_and_child_pose_are_kept():
    child2parent = np.eye(4)
    child2parent[:3, 3] = [0.0, 0.0, 0.05]
    joint = joint_in_world(hinge(parent="world", rotation_range_rad=(-1.5, 1.5), child2parent=child2parent), None)
    np.testing.assert_allclose(joint.axis_point_m, [0.1, 0.0, 0.0], atol=1e-15)
    assert joint.rotation_range_rad == pytest.approx((-1.5, 1.5), abs=1e-15)
    np.testing.assert_allclose(joint.child2parent, child2parent, atol=0.0)


def test_a_revolute_joint_without_an_axis_is_refused_by_name():
    with pytest.raises(InputError, match="post__door"):
        joint_in_world(hinge(axis_direction_parent=np.zeros(3)), None)
