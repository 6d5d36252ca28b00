"""Tests of the capture manager: capture within tolerance, joint re-derivation, release by force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from virdas_ros.core.capture import CaptureManager, CaptureSettings
from virdas_ros.core.dof import Constraint
from virdas_ros.core.errors import InputError
from virdas_ros.core.features import Feature
from virdas_ros.core.geometry import pose_to_matrix

F = Feature.make
IDENTITY_Q = [0.0, 0.0, 0.0, 1.0]
FEATURES = {f.name: f for f in [
    F("a", "r1", "plane", [0, 0, 0], [0, 0, 1]),
    F("b", "r1", "plane", [0, 0, 0], [0, 1, 0]),
    F("c", "r1", "plane", [0, 0, 0], [-1, 0, 0]),
    F("a2", "r1", "plane", [0, 0, 0.003], [0, 0, 1]),
    F("a'", "r2", "plane", [0, 0, -0.02], [0, 0, -1]),
    F("b'", "r2", "plane", [0, -0.025, 0], [0, -1, 0]),
    F("c'", "r2", "plane", [-0.05, 0, 0], [-1, 0, 0]),
]}
AA = Constraint("aa", "mate", "a", "a'")
BB = Constraint("bb", "mate", "b", "b'")
CC = Constraint("cc", "align", "c", "c'")
SEATED = np.array([0.05, 0.025, 0.02])  # r2 position when all three hold


def at(offset) -> tuple[np.ndarray, list[float]]:
    """r2 pose: the seated position plus ``offset`` (m), as (position, quaternion_xyzw)."""
    return SEATED + np.asarray(offset, dtype=float), IDENTITY_Q


def kinds(events) -> list[tuple[str, tuple[str, ...], str | None]]:
    return [(e.kind, e.constraints, e.joint) for e in events]


def test_fig1_captured_step_by_step_planar_prismatic_fixed():
    manager = CaptureManager(FEATURES, [AA, BB, CC])
    assert manager.update({"r2": at([0.2, 0.1, 0.1])}) == []
    events = manager.update({"r2": at([0.2, 0.1, 0.002])})
    assert kinds(events) == [("captured", ("aa",), None), ("joint_formed", ("aa",), "planar")]
    events = manager.update({"r2": at([0.2, 0.003, 0.0])})
    assert kinds(events) == [("captured", ("bb",), "planar"), ("joint_changed", ("aa", "bb"), "prismatic")]
    events = manager.update({"r2": at([0.004, 0.0, 0.0])})
    assert kinds(events) == [("captured", ("cc",), "prismatic"), ("joint_changed", ("aa", "bb", "cc"), "fixed")]
    assert manager.active == {"aa", "bb", "cc"}
    assert manager.joints[("r1", "r2")].joint == "fixed"


def test_joint_is_derived_at_the_snapped_pose():
    manager = CaptureManager(FEATURES, [AA, BB])
    manager.update({"r2": at([0.2, 0.004, 0.003])})
    joint = manager.joints[("r1", "r2")]
    assert joint.joint == "prismatic" and joint.findings == ()
    np.testing.assert_allclose(joint.child2scene[:3, 3], SEATED + [0.2, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(joint.axis_point_scene[1:], [0.0, 0.0], atol=1e-9)


def test_pull_off_force_releases_and_part_is_not_recaptured_until_moved_away():
    manager = CaptureManager(FEATURES, [AA, BB, CC])
    manager.update({"r2": at([0, 0, 0])})
    assert manager.update({"r2": at([0, 0, 0])}, forces_n={"r2": [0, 0, -100.0]}) == []  # pushing in
    events = manager.update({"r2": at([0, 0, 0])}, forces_n={"r2": [0, 0, 12.0]})
    assert kinds(events) == [("released", ("aa",), "fixed"), ("joint_changed", ("bb", "cc"), "prismatic")]
    assert "pulled free with 12 N > 5 N" in events[0].message
    assert manager.update({"r2": at([0, 0, 0.001])}) == []  # still close: not captured again
    assert manager.update({"r2": at([0, 0, 0.05])}) == []  # moved away along the prismatic joint
    events = manager.update({"r2": at([0, 0, 0.001])})
    assert kinds(events)[0] == ("captured", ("aa",), "prismatic")
    assert manager.joints[("r1", "r2")].joint == "fixed"


def test_force_below_threshold_or_along_free_motion_does_not_release():
    manager = CaptureManager(FEATURES, [AA, BB], CaptureSettings(release_force_n=20.0))
    manager.update({"r2": at([0, 0, 0])})
    assert manager.update({"r2": at([0, 0, 0])}, forces_n={"r2": [500.0, 0, 19.0]}) == []
    assert manager.active == {"aa", "bb"}


def test_relative_force_counts_both_parts():
    manager = CaptureManager(FEATURES, [AA])
    manager.update({"r2": at([0, 0, 0])})
    events = manager.update({}, forces_n={"r1": [0, 0, -3.0], "r2": [0, 0, 3.0]})
    assert [e.kind for e in events] == ["released", "joint_removed"]
    assert manager.joints == {}


def test_features_drifting_apart_release_the_constraint():
    manager = CaptureManager(FEATURES, [AA, BB])
    manager.update({"r2": at([0, 0, 0])})
    events = manager.update({"r2": at([0, 0.05, 0])})
    assert kinds(events) == [("released", ("bb",), "prismatic"), ("joint_changed", ("aa",), "planar")]
    assert "features moved apart" in events[0].message


def test_conflicting_capture_is_refused_and_reported():
    manager = CaptureManager(FEATURES, [AA, Constraint("aa2", "mate", "a2", "a'")])
    events = manager.update({"r2": at([0, 0, 0.001])})
    assert kinds(events)[:2] == [("captured", ("aa",), None), ("conflict", ("aa", "aa2"), None)]
    assert manager.active == {"aa"} and manager.joints[("r1", "r2")].joint == "planar"
    assert manager.update({"r2": at([0, 0, 0.001])}) == []  # reported once, not every update


def test_redundant_capture_is_reported():
    duplicate = F("a3", "r1", "plane", [1, 1, 0], [0, 0, 1])
    manager = CaptureManager({**FEATURES, "a3": duplicate}, [AA, Constraint("aa3", "mate", "a3", "a'")])
    events = manager.update({"r2": at([0, 0, 0.001])})
    assert sorted(e.constraints[0] for e in events if e.kind == "redundant") == ["aa", "aa3"]
    assert manager.joints[("r1", "r2")].joint == "planar"


def test_weak_constraint_is_captured_but_takes_no_part_in_the_joint():
    weak = Constraint("cc", "align", "c", "c'", weak=True)
    manager = CaptureManager(FEATURES, [AA, BB, weak])
    events = manager.update({"r2": at([0, 0, 0])})
    assert ("captured", ("cc",), None) in kinds(events)
    joint = manager.joints[("r1", "r2")]
    assert joint.joint == "prismatic" and joint.weak == ("cc",)


@pytest.mark.parametrize("order", list(itertools.permutations(range(3))))
def test_capture_result_does_not_depend_on_declaration_order(order):
    constraints = [[AA, BB, CC][i] for i in order]
    manager = CaptureManager(FEATURES, constraints)
    events = manager.update({"r2": at([0.001, 0.001, 0.001])})
    assert [e.kind for e in events] == ["captured"] * 3 + ["joint_formed"]
    assert manager.joints[("r1", "r2")].joint == "fixed"


def test_poses_as_matrices_and_random_placements_give_the_same_joint():
    rng = np.random.default_rng(5)
    for _ in range(10):
        from scipy.spatial.transform import Rotation

        placement = pose_to_matrix(rng.uniform(-5, 5, 3), Rotation.random(random_state=rng).as_quat())
        manager = CaptureManager(FEATURES, [AA, BB])
        seated = pose_to_matrix(SEATED + [0.1, 0.002, 0.003], IDENTITY_Q)
        manager.update({"r1": placement, "r2": placement @ seated})
        joint = manager.joints[("r1", "r2")]
        assert joint.joint == "prismatic"
        np.testing.assert_allclose(abs(joint.axis_direction_scene @ placement[:3, 0]), 1.0, atol=1e-9)


def test_bad_input_is_rejected_naming_it():
    manager = CaptureManager(FEATURES, [AA])
    with pytest.raises(InputError, match=r"unknown part 'r9'; known parts: r1, r2"):
        manager.update({"r9": np.eye(4)})
    with pytest.raises(InputError, match=r"force on part 'r2' \(N\) must be finite"):
        manager.update({}, forces_n={"r2": [0, float("nan"), 0]})
    with pytest.raises(InputError, match=r"pose of part 'r2' orientation: expected a non-zero quaternion"):
        manager.update({"r2": ([0, 0, 0], [0, 0, 0, 0])})
    with pytest.raises(InputError, match=r"CaptureSettings.release_force_n: expected a positive number, got -1"):
        CaptureSettings(release_force_n=-1)
    assert manager.active == frozenset()
