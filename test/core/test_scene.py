"""Scene files: the shipped scenes load; malformed scenes fail with a SceneError naming the culprit."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from virdas_ros.core.errors import SceneError
from virdas_ros.core.scene import load_scene_spec, parse_scene
from virdas_ros.physics.scene_loader import load_scene, load_scene_from_spec

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def scene_file(tmp_path: Path, part: dict | None = None, **top) -> Path:
    trimesh.creation.box(extents=[10.0, 20.0, 30.0]).export(str(tmp_path / "box.obj"))
    base = {"name": "box", "mesh": "box.obj", "units": "mm", "mass_kg": 1.0}
    if part is not None:
        base.update(part)
    data = {"parts": [{k: v for k, v in base.items() if v is not None}], **top}
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.mark.parametrize("name", ["peg_in_hole", "hinge_slider", "mechanism"])
def test_shipped_scenes_load(name):
    scene = load_scene(SCENES / f"{name}.yaml")
    assert all(part.mesh.is_volume for part in scene.parts)
    assert all(part.mass_kg > 0 for part in scene.parts if not part.spec.fixed)


def test_mechanism_has_many_parts_and_every_joint_type():
    spec = load_scene_spec(SCENES / "mechanism.yaml")
    assert len(spec.parts) >= 8
    assert {j.type for j in spec.joints} == {"fixed", "revolute", "prismatic", "cylindrical", "spherical", "planar",
                                              "cylinder_plane", "sphere_plane"}


def test_peg_clearance_is_small():
    peg = load_scene(SCENES / "peg_in_hole.yaml").part("peg")
    block = load_scene(SCENES / "peg_in_hole.yaml").part("block")
    diameter_m = peg.mesh.extents[0]
    assert diameter_m == pytest.approx(0.010, abs=1e-6)
    assert block.mesh.bounds[1][2] == pytest.approx(0.020)


def test_units_scale_the_mesh_and_mass_properties_come_from_it(tmp_path):
    part = load_scene(scene_file(tmp_path)).parts[0]
    assert np.allclose(part.mesh.extents, [0.01, 0.02, 0.03])
    expected_ixx = 1.0 * (0.02 ** 2 + 0.03 ** 2) / 12
    assert part.inertia_kg_m2[0, 0] == pytest.approx(expected_ixx)
    assert np.allclose(part.com_part_m, 0.0)


def test_density_gives_the_mass(tmp_path):
    part = load_scene(scene_file(tmp_path, {"mass_kg": None, "density_kg_m3": 1000.0})).parts[0]
    assert part.mass_kg == pytest.approx(1000.0 * 0.01 * 0.02 * 0.03)


def test_given_com_and_inertia_are_used(tmp_path):
    inertia = [1e-3, 2e-3, 2.5e-3, 0.0, 0.0, 0.0]
    part = load_scene(scene_file(tmp_path, {"com": [1.0, 0.0, 0.0], "inertia_kg_m2": inertia})).parts[0]
    assert np.allclose(part.com_part_m, [0.001, 0.0, 0.0])
    assert np.allclose(np.diag(part.inertia_kg_m2), inertia[:3])


def test_missing_mesh_names_the_part_and_file(tmp_path):
    with pytest.raises(SceneError, match=r"part 'box'.*nothere\.obj.*does not exist"):
        load_scene(scene_file(tmp_path, {"mesh": "nothere.obj"}))


@pytest.mark.parametrize("suffix,content", [(".obj", b"v 1 2\nf 1 2 9\n\x00\xff garbage"), (".stl", b"\x00" * 10)])
def test_corrupt_mesh_names_the_part(tmp_path, suffix, content):
    (tmp_path / f"bad{suffix}").write_bytes(content)
    with pytest.raises(SceneError, match=rf"part 'box'.*bad\{suffix}"):
        load_scene(scene_file(tmp_path, {"mesh": f"bad{suffix}"}))


@pytest.mark.parametrize("mass", [0.0, -1.0])
def test_zero_or_negative_mass_is_rejected(tmp_path, mass):
    with pytest.raises(SceneError, match=r"part 'box' mass_kg: expected a positive number"):
        load_scene_spec(scene_file(tmp_path, {"mass_kg": mass}))


def test_free_part_without_mass_is_rejected(tmp_path):
    with pytest.raises(SceneError, match=r"part 'box': a free part needs mass_kg or density_kg_m3"):
        load_scene_spec(scene_file(tmp_path, {"mass_kg": None}))


def test_bad_inertia_is_rejected(tmp_path):
    with pytest.raises(SceneError, match=r"part 'box' inertia_kg_m2.*positive definite"):
        load_scene_spec(scene_file(tmp_path, {"inertia_kg_m2": [1.0, -1.0, 1.0, 0, 0, 0]}))


def test_unknown_unit_and_key_are_rejected(tmp_path):
    with pytest.raises(SceneError, match=r"unknown length unit 'furlong'"):
        load_scene_spec(scene_file(tmp_path, {"units": "furlong"}))
    with pytest.raises(SceneError, match=r"part 'box': unknown key 'colour'"):
        load_scene_spec(scene_file(tmp_path, {"colour": "red"}))


def test_joint_naming_an_unknown_part_is_rejected(tmp_path):
    joints = [{"name": "j", "type": "revolute", "parent": "world", "child": "ghost",
               "axis_point": [0, 0, 0], "axis_direction": [0, 0, 1]}]
    with pytest.raises(SceneError, match=r"joint 'j': unknown child part 'ghost'"):
        load_scene_spec(scene_file(tmp_path, joints=joints))


def test_features_are_checked_by_the_assembly_schema(tmp_path):
    features = {"f": {"part": "ghost", "point": [0, 0, 0]}}
    with pytest.raises(SceneError, match=r"feature 'f': unknown part 'ghost'"):
        load_scene_spec(scene_file(tmp_path, features=features))


def test_malformed_yaml_names_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("parts: [\n  {name: a\n", encoding="utf-8")
    with pytest.raises(SceneError, match=r"broken\.yaml: malformed YAML at line"):
        load_scene_spec(path)


def test_parse_scene_without_files_reports_the_source():
    with pytest.raises(SceneError, match=r"^inline: parts: expected a non-empty list"):
        parse_scene({"parts": []}, source="inline")


def test_loaded_spec_round_trip(tmp_path):
    spec = load_scene_spec(scene_file(tmp_path))
    scene = load_scene_from_spec(spec)
    assert scene.part("box").spec is spec.parts[0]


@pytest.mark.parametrize("meshes, message", [
    ("meshes/piece.obj", "collision meshes: expected a list of mesh files, got a string"),
    ([["meshes/piece.obj"]], "collision meshes[0]: expected a mesh file"),
    (["meshes/piece.step"], "collision meshes[0]: expected a mesh file"),
])
def test_compound_mesh_pieces_must_be_a_list_of_mesh_files(meshes, message):
    data = {"parts": [{"name": "block", "mesh": "block.obj", "fixed": True,
                       "collision": {"shape": "compound", "meshes": meshes}}]}
    with pytest.raises(SceneError, match=re.escape(message)):
        parse_scene(data, source="s.yaml")
