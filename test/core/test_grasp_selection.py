"""Grasp selection, frames and joint free motion at the COM: nearest part, fixed parts, Table 1 bases, bad input."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.grasp_selection import (
    GraspCandidate,
    JointGeometry,
    is_constrained_by_joints,
    part_motion,
    select_grasp_part,
)

ZERO = np.zeros(3)


def joint(type_, parent="world", child="peg", axis_point=ZERO, axis=ZERO, plane_point=ZERO, normal=ZERO,
          center=ZERO, name="j"):
    return JointGeometry(name, type_, parent, child, np.asarray(axis_point, float), np.asarray(axis, float),
                         np.asarray(plane_point, float), np.asarray(normal, float), np.asarray(center, float))


def span_equal(rows, expected) -> bool:
    rows, expected = np.asarray(rows).reshape(-1, 3), np.asarray(expected, float).reshape(-1, 3)
    if rows.shape[0] != expected.shape[0]:
        return False
    if rows.shape[0] == 0:
        return True
    projector = rows.T @ rows
    return np.allclose(projector @ expected.T, expected.T, atol=1e-9)


# -- selection --------------------------------------------------------------------------------


def test_nearest_movable_part_within_radius_is_chosen() -> None:
    candidates = [GraspCandidate("far", np.array([0.04, 0, 0])), GraspCandidate("near", np.array([0, 0.02, 0])),
                  GraspCandidate("base", np.array([0.001, 0, 0]), fixed=True)]
    choice = select_grasp_part([0, 0, 0], candidates, 0.05)
    assert choice.success and choice.part_name == "near"
    assert choice.distance_m == pytest.approx(0.02)


def test_nothing_in_reach_is_a_result_naming_the_nearest() -> None:
    choice = select_grasp_part([0, 0, 0], [GraspCandidate("peg", np.array([0.3, 0, 0]))], 0.05)
    assert not choice.success and choice.part_name is None
    assert choice.nearest_name == "peg" and choice.nearest_distance_m == pytest.approx(0.3)
    empty = select_grasp_part([0, 0, 0], [GraspCandidate("base", ZERO, fixed=True)], 0.05)
    assert empty.nearest_name is None and empty.nearest_distance_m == math.inf


def test_ties_go_to_the_first_name_whatever_the_order() -> None:
    a, b = GraspCandidate("a", np.array([0.01, 0, 0])), GraspCandidate("b", np.array([-0.01, 0, 0]))
    assert select_grasp_part(ZERO, [b, a], 0.05).part_name == "a"
    assert select_grasp_part(ZERO, [a, b], 0.05).part_name == "a"


@pytest.mark.parametrize("hand, radius, match", [
    ([math.nan, 0, 0], 0.05, "must be finite"),
    ([0, 0], 0.05, r"shape \(3,\)"),
    ([0, 0, 0], 0.0, "radius_m must be finite and > 0"),
])
def test_bad_selection_input_is_refused(hand, radius, match) -> None:
    with pytest.raises(InputError, match=match):
        select_grasp_part(hand, [GraspCandidate("peg", ZERO)], radius)


# -- frames -----------------------------------------------------------------------------------


def test_constrained_by_any_non_free_joint_as_child_or_parent() -> None:
    joints = [joint("free", child="a"), joint("revolute", parent="b", child="c", axis=[0, 0, 1])]
    assert not is_constrained_by_joints("a", joints)
    assert is_constrained_by_joints("b", joints) and is_constrained_by_joints("c", joints)
    assert not is_constrained_by_joints("d", joints)


@pytest.mark.parametrize("type_, kwargs, translations, rotations", [
    ("fixed", {}, [], []),
    ("prismatic", {"axis": [0, 0, 1]}, [[0, 0, 1]], []),
    ("cylindrical", {"axis": [0, 0, 1]}, [[0, 0, 1]], [[0, 0, 1]]),
    ("planar", {"normal": [0, 0, 1]}, [[1, 0, 0], [0, 1, 0]], [[0, 0, 1]]),
    ("sphere_plane", {"normal": [0, 0, 1], "center": [0, 0, 0.1]}, [[1, 0, 0], [0, 1, 0]], np.eye(3)),
    ("cylinder_plane", {"axis": [1, 0, 0], "normal": [0, 0, 1]}, [[1, 0, 0], [0, 1, 0]], [[1, 0, 0], [0, 0, 1]]),
])
def test_table_1_bases_with_the_com_on_the_joint(type_, kwargs, translations, rotations) -> None:
    motion = part_motion("peg", ZERO if type_ != "sphere_plane" else [0, 0, 0.1], [joint(type_, **kwargs)], {})
    assert motion.constrained and motion.free_motion is not None
    assert span_equal(motion.free_motion.translation_basis_world, translations)
    assert span_equal(motion.free_motion.rotation_basis_world, rotations)


def test_hinge_lets_the_com_move_on_its_circle_and_nothing_else() -> None:
    # door hinged about z through the origin, COM 0.2 m out along x: the COM may only move along y
    motion = part_motion("door", [0.2, 0, 0.1], [joint("revolute", child="door", axis=[0, 0, 1])], {})
    assert span_equal(motion.free_motion.translation_basis_world, [[0, 1, 0]])
    assert span_equal(motion.free_motion.rotation_basis_world, [[0, 0, 1]])


def test_ball_joint_lets_the_com_move_on_its_sphere() -> None:
    motion = part_motion("ball", [0, 0, 0.1], [joint("spherical", child="ball", center=[0, 0, 0])], {})
    assert span_equal(motion.free_motion.translation_basis_world, [[1, 0, 0], [0, 1, 0]])
    assert motion.free_motion.rotation_basis_world.shape == (3, 3)


def test_geometry_is_moved_from_the_parent_frame() -> None:
    # slider on a rail part rotated 90 deg about z: the rail's x axis is the world's y axis
    rail2world = (np.array([1.0, 0, 0]), Rotation.from_euler("z", 90, degrees=True).as_quat())
    spec = joint("prismatic", parent="rail", child="slider", axis_point=[0, 0, 0], axis=[1, 0, 0])
    motion = part_motion("slider", [1.0, 0.3, 0], [spec], {"rail": rail2world}, grounded={"rail"})
    assert span_equal(motion.free_motion.translation_basis_world, [[0, 1, 0]])
    assert motion.free_motion.rotation_basis_world.shape == (0, 3)


def test_two_joints_intersect_and_the_part_may_be_the_parent() -> None:
    # prismatic along z (part is child of world) and a planar joint to a fixed base with normal x (part is parent)
    joints = [joint("prismatic", child="peg", axis=[0, 0, 1]),
              joint("planar", parent="peg", child="base", normal=[1, 0, 0], name="k")]
    motion = part_motion("peg", ZERO, joints, {"peg": (ZERO, np.array([0, 0, 0, 1.0]))}, grounded={"base"})
    assert span_equal(motion.free_motion.translation_basis_world, [[0, 0, 1]])
    assert motion.free_motion.rotation_basis_world.shape == (0, 3)


def test_joint_to_a_movable_part_constrains_but_does_not_restrict() -> None:
    motion = part_motion("arm", ZERO, [joint("revolute", parent="column", child="arm", axis=[0, 0, 1])], {})
    assert motion.constrained and motion.free_motion is None and motion.warnings == ()


def test_free_space_and_contact() -> None:
    assert part_motion("peg", ZERO, [], {}).constrained is False
    touching = part_motion("peg", ZERO, [joint("free")], {}, in_contact=True)
    assert touching.constrained and touching.free_motion is None


def test_unusable_geometry_is_a_warning_not_a_guess() -> None:
    motion = part_motion("peg", ZERO, [joint("prismatic", axis=ZERO)], {})
    assert motion.constrained and motion.free_motion is None
    assert "needs axis_direction" in motion.warnings[0]
    missing_parent = part_motion("slider", ZERO, [joint("prismatic", parent="rail", child="slider", axis=[1, 0, 0])],
                                 {}, grounded={"rail"})
    assert missing_parent.free_motion is None and "no pose known for parent 'rail'" in missing_parent.warnings[0]
    other = part_motion("peg", ZERO, [joint("other")], {})
    assert other.constrained and other.free_motion is None
