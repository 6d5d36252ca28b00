"""Joint ranges: the scene's declared range moved to a derived joint's zero, merged with limits, never widened."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.joint_motion import JointDef
from virdas_ros.core.joint_ranges import (
    UNLIMITED, JointRanges, RangeConflict, bounded_joint, coordinates, declared_in_spec_zero, declared_joints, guard_ranges,
    intersect, merged, parse_declared_joints, widens,
)


def pose(position=(0.0, 0.0, 0.0), yaw_rad=0.0):
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_euler("z", yaw_rad).as_matrix()
    matrix[:3, 3] = position
    return matrix


HINGE = JointDef.make("post__door", "revolute", "post", "door", axis_point_m=[-0.08, 0.02, 0.0],
                      axis_direction=[0, 0, 1], rotation_range_rad=(-1.5708, 1.5708))
SLIDE = JointDef.make("rail__slider", "prismatic", "rail", "slider", axis_point_m=[0.03, -0.03, 0.02],
                      axis_direction=[1, 0, 0], translation_range_m=(-0.05, 0.05))
POSES = {"post": pose((-0.08, 0.02, 0.04)), "door": pose((-0.045, 0.02, 0.04)),
         "rail": pose((0.03, -0.03, 0.015)), "slider": pose((0.03, -0.03, 0.028))}


@pytest.fixture
def declared():
    return declared_joints([HINGE, SLIDE], POSES)


def door_at(angle_rad):
    """The door's child2parent after turning by ``angle_rad`` about the post's axis (the post frame's z)."""
    zero = np.linalg.inv(POSES["post"]) @ POSES["door"]
    return pose(yaw_rad=angle_rad) @ zero


def test_coordinates_measure_the_turn_and_the_slide_from_the_scene_configuration(declared):
    hinge = declared[("post", "door")]
    angle, along = coordinates(hinge, door_at(0.4))
    assert angle == pytest.approx(0.4, abs=1e-12) and along == pytest.approx(0.0, abs=1e-12)
    slide = declared[("rail", "slider")]
    moved = np.linalg.inv(POSES["rail"]) @ POSES["slider"]
    moved[0, 3] += 0.012
    assert coordinates(slide, moved) == pytest.approx((0.0, 0.012), abs=1e-12)


def test_the_declared_range_moves_to_the_zero_of_a_joint_derived_elsewhere(declared):
    hinge = declared[("post", "door")]
    at_zero = declared_in_spec_zero(hinge, "revolute", np.array([0, 0, 1.0]), door_at(0.0))
    assert at_zero == JointRanges((-1.5708, 1.5708), UNLIMITED)
    turned = declared_in_spec_zero(hinge, "revolute", np.array([0, 0, 1.0]), door_at(0.5))
    assert turned.rotation_rad == pytest.approx((-2.0708, 1.0708))
    # The derived axis points the other way: the range flips with it.
    flipped = declared_in_spec_zero(hinge, "revolute", np.array([0, 0, -1.0]), door_at(0.5))
    assert flipped.rotation_rad == pytest.approx((-1.0708, 2.0708))
    # A joint about another axis shares no coordinate with the declared hinge.
    assert declared_in_spec_zero(hinge, "revolute", np.array([1.0, 0, 0]), door_at(0.0)) == JointRanges()
    # A cylindrical joint on the hinge's axis keeps the rotation range; the hinge bounds no slide.
    cylindrical = declared_in_spec_zero(hinge, "cylindrical", np.array([0, 0, 1.0]), door_at(0.0))
    assert cylindrical == JointRanges((-1.5708, 1.5708), UNLIMITED)


def test_merging_narrows_never_widens_and_refuses_what_does_not_overlap():
    declared = JointRanges((-1.0, 1.0), (-0.05, 0.05))
    assert merged(declared, JointRanges(), "j") == declared
    assert merged(declared, JointRanges((-0.5, 2.0), (0.0, 0.1)), "j") == JointRanges((-0.5, 1.0), (0.0, 0.05))
    with pytest.raises(RangeConflict,
                       match=r"joint 'j': translation range \[60, 70\] mm does not overlap the scene's \[-50, 50\] mm"):
        merged(declared, JointRanges(UNLIMITED, (0.06, 0.07)), "j")
    assert intersect((-1.0, 1.0), (1.0, 2.0), "rotation") == (1.0, 1.0)  # touching ranges leave one value
    assert widens((-1.0, 1.0), UNLIMITED) and not widens((-1.0, 1.0), (-1.0, 0.5))


def test_the_physics_guard_narrows_a_wider_spec_and_says_so(declared):
    hinge = declared[("post", "door")]
    result = guard_ranges(hinge, "revolute", np.array([0, 0, 1.0]), door_at(0.0), JointRanges(), "post__door")
    assert result.ranges == JointRanges((-1.5708, 1.5708), UNLIMITED)
    assert "wider than the scene declares" in result.note and "[-90, 90] deg" in result.note
    narrower = guard_ranges(hinge, "revolute", np.array([0, 0, 1.0]), door_at(0.0), JointRanges((-0.2, 0.3)), "post__door")
    assert narrower.ranges == JointRanges((-0.2, 0.3)) and narrower.note is None
    with pytest.raises(RangeConflict, match="rotation range"):
        guard_ranges(hinge, "revolute", np.array([0, 0, 1.0]), door_at(0.0), JointRanges((2.0, 3.0)), "post__door")
    # A pair the scene declares nothing for takes what it is sent.
    assert guard_ranges(None, "revolute", None, None, JointRanges((2.0, 3.0)), "x").ranges == JointRanges((2.0, 3.0))


def test_declared_joints_are_parsed_one_at_a_time():
    raw = [{"name": "post__door", "type": "revolute", "parent": "post", "child": "door", "axis_point": [0, 0, 0],
            "axis_direction": [0, 0, 1], "rotation_range_rad": [-1, 1]},
           {"name": "bad", "type": "revolute", "parent": "nowhere", "child": "door"}]
    good, rejected = parse_declared_joints(raw, {"post", "door"}, "s.yaml")
    assert [j.name for j in good] == ["post__door"]
    assert len(rejected) == 1 and "unknown parent part 'nowhere'" in rejected[0] and rejected[0].startswith("s.yaml: ")
    assert parse_declared_joints({"not": "a list"}, set(), "s.yaml")[1] == [
        "s.yaml: 'joints' must be a list; no declared joint ranges apply"]
    assert math.isinf(UNLIMITED[1])


def test_a_spec_joint_is_bounded_by_the_declared_one_and_the_narrowing_noted(declared):
    wide = JointDef.make("post__door", "revolute", "post", "door", axis_point_m=[-0.08, 0.02, 0.0], axis_direction=[0, 0, 1])
    bounded, note = bounded_joint(wide, declared[("post", "door")], np.array([0, 0, 1.0]), door_at(0.0))
    assert bounded.rotation_range_rad == pytest.approx((-1.5708, 1.5708)) and bounded.translation_range_m is None
    assert "wider than the scene declares" in note
    assert (bounded.name, bounded.type, bounded.parent, bounded.child) == (wide.name, wide.type, wide.parent, wide.child)
    narrow = JointDef.make("post__door", "revolute", "post", "door", axis_point_m=[-0.08, 0.02, 0.0],
                           axis_direction=[0, 0, 1], rotation_range_rad=(-0.2, 0.3))
    assert bounded_joint(narrow, declared[("post", "door")], np.array([0, 0, 1.0]), door_at(0.0)) == (narrow, None)
    assert bounded_joint(wide, None, None, None) == (wide, None)
    outside = JointDef.make("post__door", "revolute", "post", "door", axis_point_m=[-0.08, 0.02, 0.0],
                            axis_direction=[0, 0, 1], rotation_range_rad=(2.0, 3.0))
    with pytest.raises(RangeConflict, match="rotation range"):
        bounded_joint(outside, declared[("post", "door")], np.array([0, 0, 1.0]), door_at(0.0))
