"""Tests of the DOF analysis: Table 1, the paper's Fig. 1, order, parameters, findings, properties."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.dof import (
    Constraint, JointResult, Limits, analyze_constraints, classify, free_twists,
    validate_constraint,
)
from virdas_ros.core.errors import ConstraintError, InputError
from virdas_ros.core.features import Feature
from virdas_ros.core.geometry import as_transform, pose_to_matrix

F = Feature.make


def run(features: list[Feature], constraints: list[Constraint], poses: dict | None = None) -> JointResult:
    results = analyze_constraints(constraints, {f.name: f for f in features}, poses or {})
    assert len(results) == 1
    return results[0]


def kinds(result: JointResult) -> set[str]:
    return {f.kind for f in result.findings}


# Fig. 1: block r2 (0.1 x 0.05 x 0.04 m, frame at its centre) in the slot of r1.
R2_POSE = pose_to_matrix([0.05, 0.025, 0.02], [0, 0, 0, 1])
FIG1 = [
    F("a", "r1", "plane", [0, 0, 0], [0, 0, 1]),
    F("b", "r1", "plane", [0, 0, 0], [0, 1, 0]),
    F("c", "r1", "plane", [0, 0, 0], [-1, 0, 0]),
    F("a'", "r2", "plane", [0, 0, -0.02], [0, 0, -1]),
    F("b'", "r2", "plane", [0, -0.025, 0], [0, -1, 0]),
    F("c'", "r2", "plane", [-0.05, 0, 0], [-1, 0, 0]),
]
AA = Constraint("aa", "mate", "a", "a'")
BB = Constraint("bb", "mate", "b", "b'")
CC = Constraint("cc", "align", "c", "c'")

# Peg r2 in the hole of plate r1: hole axis through (0.1, 0.05, 0) along z, plate top z = 0.01.
PEG = [
    F("hole", "r1", "axis", [0.1, 0.05, 0.0], [0, 0, 1]),
    F("top", "r1", "plane", [0.0, 0.0, 0.01], [0, 0, 1]),
    F("peg", "r2", "axis", [0.1, 0.05, 0.3], [0, 0, -1]),
    F("shoulder", "r2", "plane", [0.1, 0.06, 0.01], [0, 0, -1]),
    F("c1", "r1", "point", [1, 2, 3]),
    F("c2", "r2", "point", [1, 2, 3]),
    F("rod", "r2", "axis", [0.0, 0.0, 0.05], [1, 1, 0]),
    F("tip", "r2", "point", [0.1, 0.05, 3.0]),
]
INSERT = Constraint("ins", "insert", "hole", "peg")
SHOULDER = Constraint("sh", "mate", "top", "shoulder")

TABLE_CASES = {
    "fixed": (FIG1, [AA, BB, CC], ("R4", "T4", 0)),
    "revolute": (PEG, [INSERT, SHOULDER], ("R2", "T4", 1)),
    "prismatic": (FIG1, [AA, BB], ("R4", "T2", 1)),
    "cylindrical": (PEG, [INSERT], ("R2", "T2", 2)),
    "spherical": (PEG, [Constraint("s", "coincident", "c1", "c2")], ("R3", "T4", 3)),
    "planar": (FIG1, [AA], ("R1", "T1", 3)),
    "cylinder_plane": (PEG, [Constraint("l", "line_on_plane", "top", "rod", offset_m=0.04)], ("R1+R2", "T1", 4)),
    "sphere_plane": (PEG, [Constraint("p", "point_on_plane", "top", "c2", offset_m=2.99)], ("R3", "T1", 5)),
    "free": (PEG, [Constraint("p", "parallel", "top", "shoulder", weak=True)], ("R0", "T0", 6)),
}


@pytest.mark.parametrize("joint", list(TABLE_CASES))
def test_table1_rows_from_constraints(joint):
    features, constraints, (rotation, translation, dof) = TABLE_CASES[joint]
    poses = {"r2": R2_POSE} if features is FIG1 else {}
    result = run(features, constraints, poses)
    assert (result.joint, result.motion.rotation, result.motion.translation, result.dof) == (
        joint, rotation, translation, dof)
    assert result.ok
    assert result.motion.twists_scene.shape == (dof, 6)


@pytest.mark.parametrize("constraint, classes", [
    (Constraint("l", "point_on_line", "hole", "tip"), ("R3", "T2", 4)),
    (Constraint("p", "parallel", "top", "shoulder"), ("R1", "T0", 4)),
    (Constraint("q", "parallel", "hole", "rod"), ("R1", "T0", 4)),
])
def test_other_motion_spaces_keep_their_classes(constraint, classes):
    if constraint.b == "rod":  # rod is along (1, 1, 0): make a parallel pair of axes instead
        features = PEG + [F("rod2", "r2", "axis", [0.3, 0, 0], [0, 0, 2])]
        constraint = Constraint("q", "parallel", "hole", "rod2")
    else:
        features = PEG
    result = run(features, [constraint])
    assert (result.joint, result.motion.rotation, result.motion.translation, result.dof) == ("other", *classes)


def test_each_constraint_reports_its_own_free_motion():
    result = run(FIG1, [AA, BB, CC], {"r2": R2_POSE})
    assert {n: (m.rotation, m.translation, m.dof) for n, m in result.constraint_motions.items()} == {
        "aa": ("R1", "T1", 3), "bb": ("R1", "T1", 3), "cc": ("R1", "T1", 3)}
    insert = run(PEG, [INSERT]).constraint_motions["ins"]
    assert (insert.rotation, insert.translation, insert.dof) == ("R2", "T2", 2)


def test_fig1_sequence_planar_prismatic_fixed():
    poses = {"r2": R2_POSE}
    assert run(FIG1, [AA], poses).joint == "planar"
    assert run(FIG1, [AA, BB], poses).joint == "prismatic"
    fixed = run(FIG1, [AA, BB, CC], poses)
    assert fixed.joint == "fixed"
    np.testing.assert_allclose(fixed.child2parent, R2_POSE, atol=1e-12)


def test_fig1_with_weak_align_stays_prismatic_and_reports_it():
    weak = Constraint("cc", "align", "c", "c'", weak=True)
    result = run(FIG1, [AA, BB, weak], {"r2": R2_POSE})
    assert (result.joint, result.dof) == ("prismatic", 1)
    assert result.weak == ("cc",) and result.strong == ("aa", "bb")
    assert result.findings == ()


@pytest.mark.parametrize("order", list(itertools.permutations(range(3))))
def test_fig1_result_does_not_depend_on_order(order):
    reference = run(FIG1, [AA, BB, CC], {"r2": R2_POSE}).to_dict()
    constraints = [[AA, BB, CC][i] for i in order]
    assert run(FIG1, constraints, {"r2": R2_POSE}).to_dict() == reference


@pytest.mark.parametrize("order", list(itertools.permutations(range(4))))
def test_revolute_with_redundancy_does_not_depend_on_order(order):
    extra = F("hole2", "r1", "axis", [0.1, 0.05, -0.2], [0, 0, -1])
    constraints = [INSERT, SHOULDER, Constraint("ins2", "insert", "hole2", "peg"),
                   Constraint("w", "parallel", "top", "shoulder", weak=True)]
    reference = run(PEG + [extra], constraints)
    result = run(PEG + [extra], [constraints[i] for i in order])
    assert result.joint == reference.joint == "revolute"
    np.testing.assert_allclose(result.axis_point_scene, reference.axis_point_scene, atol=1e-12)
    np.testing.assert_allclose(result.axis_direction_scene, reference.axis_direction_scene, atol=1e-12)
    assert result.findings == reference.findings
    assert {f.constraints[0] for f in result.findings if f.kind == "redundant"} == {"ins", "ins2"}


def test_prismatic_axis_of_two_mates_is_their_intersection_line():
    result = run(FIG1, [AA, BB], {"r2": R2_POSE})
    line = np.cross([0, 0, 1], [0, 1, 0])
    assert abs(abs(result.axis_direction_scene @ line) - 1.0) < 1e-12
    assert abs(result.axis_point_scene[2]) < 1e-12 and abs(result.axis_point_scene[1]) < 1e-12


def test_revolute_axis_of_peg_in_hole_lies_on_hole_axis():
    result = run(PEG, [INSERT, SHOULDER])
    np.testing.assert_allclose(result.axis_direction_scene, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(result.axis_point_scene[:2], [0.1, 0.05], atol=1e-12)


def test_plane_sphere_and_cylinder_parameters():
    planar = run(FIG1, [AA], {"r2": R2_POSE})
    np.testing.assert_allclose(planar.plane_normal_scene, [0, 0, 1], atol=1e-12)
    assert abs(planar.plane_point_scene[2]) < 1e-12
    spherical = run(*TABLE_CASES["spherical"][:2])
    np.testing.assert_allclose(spherical.center_scene, [1, 2, 3], atol=1e-12)
    sphere_plane = run(*TABLE_CASES["sphere_plane"][:2])
    np.testing.assert_allclose(sphere_plane.center_scene, [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(sphere_plane.plane_normal_scene, [0, 0, 1], atol=1e-12)
    cylinder = run(*TABLE_CASES["cylinder_plane"][:2])
    np.testing.assert_allclose(cylinder.axis_direction_scene, np.array([1, 1, 0]) / np.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(np.cross(cylinder.axis_point_scene - [0, 0, 0.05], [1, 1, 0]), 0, atol=1e-12)
    assert abs(cylinder.plane_point_scene[2] - 0.01) < 1e-12


def test_limits_are_intersected_and_empty_ranges_reported():
    hinge = [Constraint("ins", "insert", "hole", "peg", limits=Limits(rotation_rad=(-1.0, 2.0))),
             Constraint("sh", "mate", "top", "shoulder", limits=Limits(rotation_rad=(0.0, 3.0)))]
    limits = run(PEG, hinge).limits
    assert limits.rotation_rad == pytest.approx((0.0, 2.0), rel=1e-12, abs=1e-15) and limits.translation_m is None
    clash = [hinge[0], Constraint("sh", "mate", "top", "shoulder", limits=Limits(rotation_rad=(2.5, 3.0)))]
    result = run(PEG, clash)
    assert kinds(result) == {"empty_limits"} and not result.ok


def test_redundant_duplicate_mate_is_named():
    features = FIG1 + [F("a2", "r1", "plane", [0.3, 0.2, 0], [0, 0, 1])]
    result = run(features, [AA, Constraint("aa2", "mate", "a2", "a'")], {"r2": R2_POSE})
    assert result.joint == "planar" and result.ok
    redundant = [f for f in result.findings if f.kind == "redundant"]
    assert sorted(f.constraints for f in redundant) == [("aa", "aa2"), ("aa2", "aa")]


def test_parallel_mates_at_incompatible_distances_conflict_naming_both():
    features = FIG1 + [F("a2", "r1", "plane", [0, 0, 0.02], [0, 0, 1])]
    result = run(features, [AA, Constraint("aa2", "mate", "a2", "a'")], {"r2": R2_POSE})
    conflicts = [f for f in result.findings if f.kind == "conflict"]
    assert len(conflicts) == 1 and set(conflicts[0].constraints) == {"aa", "aa2"}
    assert "cannot hold together" in conflicts[0].message and not result.ok


def test_insert_not_coaxial_at_the_pose_is_a_conflict_naming_it():
    off = F("off", "r2", "axis", [0.1, 0.051, 0.3], [0, 0, 1])
    result = run(PEG + [off], [Constraint("i", "insert", "hole", "off")])
    conflicts = [f for f in result.findings if f.kind == "conflict"]
    assert [f.constraints for f in conflicts] == [("i",)]
    assert "0.001 m" in conflicts[0].message and not result.ok


def test_weak_constraint_that_cannot_hold_is_reported_not_a_conflict():
    tilted = F("tilted", "r2", "plane", [0, 0, 0], [1, 0, 1])
    result = run(PEG + [tilted], [INSERT, SHOULDER, Constraint("w", "parallel", "top", "tilted", weak=True)])
    assert result.joint == "revolute" and result.ok
    assert [(f.kind, f.constraints) for f in result.findings] == [("weak_unsatisfied", ("w",))]


def test_helical_subspace_is_other():
    # one screw with pitch 0.1 about z through the centre: omega = z, v_hat = 0.1 z
    screw = np.array([[0, 0, 1, 0, 0, 0.1]]) / np.linalg.norm([1, 0.1])
    rows = free_twists(free_twists(screw, 1e-6), 1e-6)
    assert rows.shape == (1, 6)
    assert classify(rows, 1e-6).joint == "other"


# ---------------------------------------------------------------------------------------------
# Properties with seeded randomness


def random_transform(rng: np.random.Generator, spread_m: float = 10.0) -> np.ndarray:
    return pose_to_matrix(rng.uniform(-spread_m, spread_m, 3), Rotation.random(random_state=rng).as_quat())


PROPERTY_CASES = ["fixed", "revolute", "prismatic", "cylindrical", "spherical", "planar",
                  "cylinder_plane", "sphere_plane"]


@pytest.mark.parametrize("joint", PROPERTY_CASES)
def test_rigid_placement_of_the_whole_assembly_moves_parameters_with_it(joint):
    features, constraints, classes = TABLE_CASES[joint]
    base_poses = {"r1": np.eye(4), "r2": R2_POSE if features is FIG1 else np.eye(4)}
    reference = run(features, constraints, base_poses)
    rng = np.random.default_rng(20030723)
    for _ in range(20):
        placement = random_transform(rng)
        moved = run(features, constraints, {p: placement @ pose for p, pose in base_poses.items()})
        assert (moved.joint, moved.motion.rotation, moved.motion.translation, moved.dof) == (joint, *classes)
        rotation, shift = placement[:3, :3], placement[:3, 3]
        for name in ("axis_point_scene", "plane_point_scene", "center_scene"):
            if getattr(reference, name) is not None:
                np.testing.assert_allclose(getattr(moved, name), rotation @ getattr(reference, name) + shift, atol=1e-9)
        for name in ("axis_direction_scene", "plane_normal_scene"):
            if getattr(reference, name) is not None:
                np.testing.assert_allclose(getattr(moved, name), rotation @ getattr(reference, name), atol=1e-9)
        np.testing.assert_allclose(moved.child2parent, reference.child2parent, atol=1e-9)
        assert moved.findings == ()


def feature_in_part(name, part, part2scene, kind, point_scene, direction_scene=None) -> Feature:
    """A feature given in the scene, expressed in its part's frame."""
    scene2part = np.linalg.inv(part2scene)
    point = scene2part[:3, :3] @ point_scene + scene2part[:3, 3]
    direction = None if direction_scene is None else scene2part[:3, :3] @ direction_scene
    return F(name, part, kind, point, direction)


def first_order_residual(result: JointResult, constraints, features, poses, epsilon=1e-6) -> float:
    """Largest constraint residual after moving the child by epsilon along each free twist."""
    from virdas_ros.core.dof import residuals

    worst = 0.0
    for twist in result.motion.twists_scene:
        step = np.eye(4)
        step[:3, :3] = Rotation.from_rotvec(epsilon * twist[:3]).as_matrix()
        step[:3, 3] = epsilon * twist[3:]
        moved = dict(poses, r2=step @ result.child2scene)
        scene = {f.name: f.in_scene(moved[f.part]) for f in features}
        worst = max([worst] + [max(r.distance_m, r.angle_rad) for r in residuals(constraints, scene).values()])
    return worst


def test_random_mate_pairs_give_prismatic_along_intersection_and_twists_keep_constraints():
    rng = np.random.default_rng(7)
    for _ in range(25):
        poses = {"r1": random_transform(rng, 2.0), "r2": random_transform(rng, 2.0)}
        corner = rng.uniform(-3, 3, 3)
        n1 = Rotation.random(random_state=rng).apply([0, 0, 1])
        n2 = np.cross(n1, rng.normal(size=3))
        n2 /= np.linalg.norm(n2)
        features = [
            feature_in_part("p1", "r1", poses["r1"], "plane", corner, n1),
            feature_in_part("p2", "r1", poses["r1"], "plane", corner, n2),
            feature_in_part("q1", "r2", poses["r2"], "plane", corner + 0.1 * n2, -n1),
            feature_in_part("q2", "r2", poses["r2"], "plane", corner + 0.2 * n1, -n2),
        ]
        constraints = [Constraint("m1", "mate", "p1", "q1"), Constraint("m2", "mate", "p2", "q2")]
        result = run(features, constraints, poses)
        assert (result.joint, result.dof) == ("prismatic", 1) and result.findings == ()
        line = np.cross(n1, n2) / np.linalg.norm(np.cross(n1, n2))
        assert abs(abs(result.axis_direction_scene @ line) - 1.0) < 1e-9
        assert abs(n1 @ (result.axis_point_scene - corner)) < 1e-9
        assert abs(n2 @ (result.axis_point_scene - corner)) < 1e-9
        assert first_order_residual(result, constraints, features, poses) < 1e-9


def test_random_peg_in_hole_gives_revolute_on_hole_axis():
    rng = np.random.default_rng(11)
    for _ in range(25):
        poses = {"r1": random_transform(rng, 2.0), "r2": random_transform(rng, 2.0)}
        hole_point = rng.uniform(-3, 3, 3)
        hole_direction = Rotation.random(random_state=rng).apply([0, 0, 1])
        features = [
            feature_in_part("hole", "r1", poses["r1"], "axis", hole_point, hole_direction),
            feature_in_part("top", "r1", poses["r1"], "plane", hole_point + 0.3 * hole_direction, hole_direction),
            feature_in_part("peg", "r2", poses["r2"], "axis", hole_point - 0.5 * hole_direction, -hole_direction),
            feature_in_part("shoulder", "r2", poses["r2"], "plane", hole_point + 0.3 * hole_direction
                            + 0.02 * np.cross(hole_direction, [1, 0, 0]), -hole_direction),
        ]
        constraints = [INSERT, SHOULDER]
        result = run(features, constraints, poses)
        assert (result.joint, result.dof) == ("revolute", 1) and result.findings == ()
        np.testing.assert_allclose(result.axis_direction_scene, hole_direction, atol=1e-9)
        offset = result.axis_point_scene - hole_point
        np.testing.assert_allclose(np.cross(offset, hole_direction), 0.0, atol=1e-9)
        assert first_order_residual(result, constraints, features, poses) < 1e-9


def test_dof_is_six_minus_row_rank_for_random_point_sets():
    rng = np.random.default_rng(3)
    for count in range(1, 7):
        points = rng.uniform(-1, 1, (count, 3))
        plane_normal = np.array([0.0, 0.0, 1.0])
        features = [F("floor", "r1", "plane", [0, 0, 0], plane_normal)]
        features += [F(f"p{i}", "r2", "point", [x, y, 0.0]) for i, (x, y, _) in enumerate(points)]
        constraints = [Constraint(f"c{i}", "point_on_plane", "floor", f"p{i}") for i in range(count)]
        result = run(features, constraints)
        expected = {1: 5, 2: 4}.get(count, 3)  # three or more generic points on a plane: planar
        assert result.dof == expected
        assert result.joint == {5: "sphere_plane", 4: "cylinder_plane", 3: "planar"}[expected]
        assert (len([f for f in result.findings if f.kind == "redundant"]) > 0) == (count > 3)


# ---------------------------------------------------------------------------------------------
# Bad input


FEATURES = {f.name: f for f in PEG}


@pytest.mark.parametrize("constraint, message", [
    (Constraint("c3", "mate", "top", "b9"), r"constraint 'c3': unknown feature 'b9'"),
    (Constraint("c3", "glue", "top", "shoulder"), r"constraint 'c3': unknown type 'glue'"),
    (Constraint("c3", "mate", "hole", "shoulder"), r"constraint 'c3': type 'mate' needs features plane/plane"),
    (Constraint("c3", "mate", "top", "top"), r"constraint 'c3': features 'top' and 'top' are both on part 'r1'"),
    (Constraint("c3", "insert", "hole", "peg", offset_m=0.1), r"constraint 'c3': offset is not defined for type 'insert'"),
    (Constraint("c3", "mate", "top", "shoulder", offset_m=float("nan")), r"constraint 'c3': offset must be finite"),
    (Constraint("c3", "insert", "hole", "peg", limits=Limits(rotation_rad=(1.0, 0.0))), r"constraint 'c3': limits rotation"),
])
def test_malformed_constraints_raise_naming_the_culprit(constraint, message):
    with pytest.raises(ConstraintError, match=message):
        validate_constraint(constraint, FEATURES)


def test_duplicate_constraint_names_are_rejected():
    with pytest.raises(ConstraintError, match=r"constraint 'ins': the name is used more than once"):
        analyze_constraints([INSERT, INSERT], FEATURES, {})


@pytest.mark.parametrize("args, message", [
    (("f", "r1", "plane", [0, 0, 0], [0, 0, 0]), r"feature 'f' normal: expected a non-zero direction"),
    (("f", "r1", "axis", [0, 0, 0], [0, 0, 0]), r"feature 'f' direction: expected a non-zero direction"),
    (("f", "r1", "point", [0, float("nan"), 0]), r"feature 'f' point must be finite"),
    (("f", "r1", "point", [0, 0]), r"feature 'f' point must have shape \(3,\), got \(2,\)"),
    (("f", "r1", "cone", [0, 0, 0]), r"feature 'f': unknown kind 'cone'"),
    (("f", "r1", "plane", [0, 0, 0]), r"feature 'f': a plane needs a normal"),
])
def test_malformed_features_raise_naming_the_feature(args, message):
    with pytest.raises(InputError, match=message):
        F(*args)


def test_malformed_poses_raise():
    with pytest.raises(InputError, match=r"pose orientation: expected a non-zero quaternion"):
        pose_to_matrix([0, 0, 0], [0, 0, 0, 0])
    with pytest.raises(InputError, match=r"pose: the 3x3 block is not a rotation matrix"):
        as_transform(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(InputError, match=r"pose: expected shape \(4, 4\), got shape \(3, 3\)"):
        as_transform(np.eye(3))

