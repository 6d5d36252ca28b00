"""Tests of the assembly YAML loader: schema, poses, validation messages."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from virdas_ros.core.assembly import load_assembly, parse_assembly
from virdas_ros.core.errors import ConstraintError, SceneError


def parse(text: str):
    return parse_assembly(yaml.safe_load(text), "t.yaml")


def test_parts_default_to_identity_and_are_implied_by_features():
    assembly = parse("features:\n  f1: {part: p1, point: [1, 2, 3]}\n")
    np.testing.assert_allclose(assembly.part2scene["p1"], np.eye(4), rtol=0, atol=1e-12)
    np.testing.assert_allclose(assembly.features["f1"].point_part, [1, 2, 3], rtol=0, atol=1e-12)


def test_pose_uses_scipy_xyzw_order_and_normalises():
    assembly = parse("parts:\n  p1: {position: [1, 0, 0], orientation: [0, 0, 2, 2]}\n")
    pose = assembly.part2scene["p1"]
    np.testing.assert_allclose(pose[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # 90 deg about z
    np.testing.assert_allclose(pose[:3, 3], [1, 0, 0])


def test_features_are_in_the_part_frame():
    text = ("parts:\n  p1: {position: [0, 0, 1], orientation: [1, 0, 0, 0]}\n"
            "features:\n  f1: {part: p1, plane: {point: [0, 0, 0.5], normal: [0, 0, 3]}}\n")
    feature = parse(text).features["f1"]
    np.testing.assert_allclose(feature.direction_part, [0, 0, 1], rtol=0, atol=1e-12)
    scene = feature.in_scene(parse(text).part2scene["p1"])
    np.testing.assert_allclose(scene.point_scene, [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(scene.direction_scene, [0, 0, -1], atol=1e-12)


def test_constraint_fields_and_limits():
    text = ("features:\n  x1: {part: p1, axis: {point: [0,0,0], direction: [0,0,1]}}\n"
            "  x2: {part: p2, axis: {point: [0,0,0], direction: [0,0,1]}}\n"
            "constraints:\n  pin: {type: insert, a: x1, b: x2, name: pin, weak: true,"
            " limits: {rotation: [-1, 1], translation: [0, 0.2]}}\n")
    constraint = parse(text).constraints["pin"]
    assert (constraint.type, constraint.a, constraint.b, constraint.weak) == ("insert", "x1", "x2", True)
    assert constraint.limits.rotation_rad == pytest.approx((-1.0, 1.0), rel=1e-12)
    assert constraint.limits.translation_m == pytest.approx((0.0, 0.2), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("text, error, message", [
    ("parts: [a, b]\n", SceneError, r"t\.yaml: parts: expected a mapping, got a list"),
    ("scene: {}\n", SceneError, r"t\.yaml: the file: unknown key 'scene'; expected parts, features, constraints"),
    ("parts:\n  p1: {position: [0, 0]}\n", SceneError, r"part 'p1' position: expected a list of 3 numbers"),
    ("parts:\n  p1: {position: [0, 0, true]}\n", SceneError, r"part 'p1' position: expected a number, got True"),
    ("features:\n  f1: {point: [0, 0, 0]}\n", SceneError, r"feature 'f1': expected 'part: <part name>', got None"),
    ("features:\n  f1: {part: p1, axis: {point: [0, 0, 0]}}\n", SceneError, r"feature 'f1' axis: missing 'direction'"),
    ("features:\n  f1: {part: p1, plane: {point: [0, 0, 0], direction: [0, 0, 1]}}\n", SceneError,
     r"feature 'f1' plane: unknown key 'direction'; expected point, normal"),
    ("features:\n  f1: {part: p1, point: [0, 0, 0]}\nconstraints:\n  c1: {type: mate, a: f1}\n", ConstraintError,
     r"constraint 'c1': expected 'b: <feature name>', got None"),
    ("features:\n  f1: {part: p1, point: [0, 0, 0]}\n  f2: {part: p2, point: [0, 0, 0]}\n"
     "constraints:\n  c1: {type: coincident, a: f1, b: f2, name: c2}\n", ConstraintError,
     r"constraint 'c1': 'name' 'c2' differs from the key 'c1'"),
    ("features:\n  f1: {part: p1, point: [0, 0, 0]}\n  f2: {part: p2, point: [0, 0, 0]}\n"
     "constraints:\n  c1: {type: coincident, a: f1, b: f2, limits: {rotation: [1, 0]}}\n", ConstraintError,
     r"constraint 'c1' limits rotation: expected \[min, max\] with min <= max"),
    ("features:\n  f1: {part: p1, point: [0, 0, 0]}\n  f2: {part: p2, point: [0, 0, 0]}\n"
     "constraints:\n  c1: {type: coincident, a: f1, b: f2, offset: .nan}\n", ConstraintError,
     r"constraint 'c1' offset: expected a finite number"),
    ("features:\n  1: {part: p1, point: [0, 0, 0]}\n", SceneError, r"features: names must be strings, got 1"),
])
def test_malformed_files_name_the_culprit(text, error, message):
    with pytest.raises(error, match=message):
        parse(text)


def test_load_missing_and_malformed_files(tmp_path):
    with pytest.raises(SceneError, match=r"nope\.yaml: no such file"):
        load_assembly(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("features: {f1: [1, 2\n", encoding="utf-8")
    with pytest.raises(SceneError, match=r"bad\.yaml: malformed YAML at line 2, column 1"):
        load_assembly(bad)


def test_round_trip_analysis_of_a_written_file(tmp_path):
    path = tmp_path / "ball.yaml"
    path.write_text("features:\n  c1: {part: cup, point: [0.1, 0.2, 0.3]}\n  c2: {part: ball, point: [0.1, 0.2, 0.3]}\n"
                    "constraints:\n  socket: {type: coincident, a: c1, b: c2}\n", encoding="utf-8")
    [result] = load_assembly(path).analyze()
    assert (result.parent, result.child, result.joint) == ("cup", "ball", "spherical")
    np.testing.assert_allclose(result.center_scene, [0.1, 0.2, 0.3], atol=1e-12)
