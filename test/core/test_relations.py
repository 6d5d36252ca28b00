"""Tolerant relation loading and joint geometry in the parent frame."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.assembly import parse_assembly
from virdas_ros.core.errors import SceneError
from virdas_ros.core.relations import joint_in_parent_frame, load_relations

HINGE = """
parts:
  base: {position: [0, 0, 0]}
  door: {position: [0, 0, 0]}
features:
  pin_axis: {part: base, axis: {point: [0.1, 0, 0], direction: [0, 0, 1]}}
  hole_axis: {part: door, axis: {point: [0.1, 0, 0], direction: [0, 0, 1]}}
  base_top: {part: base, plane: {point: [0, 0, 0.01], normal: [0, 0, 1]}}
  door_bottom: {part: door, plane: {point: [0, 0, 0.01], normal: [0, 0, -1]}}
  broken: {part: door, plane: {point: [0, 0, 0], normal: [0, 0, 0]}}
constraints:
  pin: {type: insert, a: pin_axis, b: hole_axis}
  seat: {type: mate, a: base_top, b: door_bottom}
  bad_type: {type: glue, a: base_top, b: door_bottom}
  uses_broken: {type: mate, a: base_top, b: broken}
"""


def test_bad_relations_are_rejected_one_by_one_and_the_rest_served(tmp_path):
    path = tmp_path / "hinge.yaml"
    path.write_text(HINGE)
    relations = load_relations(path)
    assert sorted(relations.constraints) == ["pin", "seat"]
    assert sorted(relations.features) == ["base_top", "door_bottom", "hole_axis", "pin_axis"]
    assert len(relations.rejected) == 3
    assert any("'broken'" in line and "zero" in line for line in relations.rejected)
    assert any("'bad_type'" in line and "glue" in line for line in relations.rejected)
    assert any("'uses_broken'" in line for line in relations.rejected)


def test_scene_files_with_a_list_of_parts_load():
    relations = load_relations("scenes/peg_in_hole.yaml")
    assert relations.rejected == []
    assert {"peg_insert", "peg_seat"} <= set(relations.constraints)
    assert relations.part2scene["peg"][:3, 3] == pytest.approx([0.05, 0.0, 0.015])


@pytest.mark.parametrize("text, match", [
    ("parts: [1, 2", "malformed YAML"),
    ("- just a list", "expected a mapping"),
    ("features: [a, b]", "must be mappings"),
])
def test_a_malformed_file_is_one_clear_error(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SceneError, match=match):
        load_relations(path)


def test_missing_file_is_a_scene_error(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        load_relations(tmp_path / "absent.yaml")


def test_joint_geometry_in_the_parent_frame_does_not_depend_on_where_the_assembly_is():
    rng = np.random.default_rng(7)
    import yaml

    data = yaml.safe_load(HINGE)
    for name in ("broken",):
        data["features"].pop(name)
    for name in ("bad_type", "uses_broken"):
        data["constraints"].pop(name)
    reference = joint_in_parent_frame(parse_assembly(data).analyze()[0])
    for _ in range(10):
        rotation = Rotation.random(random_state=rng)
        position = rng.uniform(-1, 1, 3)
        pose = {"position": position.tolist(), "orientation": rotation.as_quat().tolist()}
        data["parts"] = {"base": pose, "door": pose}
        moved = joint_in_parent_frame(parse_assembly(data).analyze()[0])
        np.testing.assert_allclose(moved.axis_direction, reference.axis_direction, atol=1e-9)
        # the axis point may slide along the axis; its distance from the reference axis is zero
        offset = moved.axis_point - reference.axis_point
        np.testing.assert_allclose(offset - offset.dot(reference.axis_direction) * reference.axis_direction, 0, atol=1e-9)
