"""Tests of `virdas analyze`: in-process runs of main() on example and broken files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from virdas_ros.cli.analyze import ROUND_OFF, clean_geometry, clean_round_off
from virdas_ros.cli.main import main
from virdas_ros.core.relations import load_assembly_or_scene

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "analyze"


def analyze_json(capsys, path) -> list[dict]:
    assert main(["analyze", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    return json.loads(captured.out)


def test_fig1_is_fixed(capsys):
    [pair] = analyze_json(capsys, EXAMPLES / "fig1.yaml")
    assert (pair["parent"], pair["child"], pair["joint"], pair["rotation"], pair["translation"], pair["dof"]) == (
        "r1", "r2", "fixed", "R4", "T4", 0)
    assert pair["findings"] == [] and pair["weak"] == []


def test_fig1_with_weak_align_is_prismatic_along_the_slot(capsys):
    [pair] = analyze_json(capsys, EXAMPLES / "fig1_weak.yaml")
    assert (pair["joint"], pair["rotation"], pair["translation"], pair["dof"]) == ("prismatic", "R4", "T2", 1)
    assert pair["weak"] == ["cc"]
    # The computed axis carries round-off of the order of 1e-15 that depends on the CPU...
    [result] = load_assembly_or_scene(EXAMPLES / "fig1_weak.yaml").analyze()
    np.testing.assert_allclose(result.axis_direction_scene, [-1.0, 0.0, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.axis_point_scene[1:], [0.0, 0.0], rtol=0, atol=1e-12)
    # ...and the JSON printed is cleaned of it, so a user (and this test) reads exact values.
    assert pair["axis"]["direction"] == [-1.0, 0.0, 0.0]
    assert pair["axis"]["point"][1:] == [0.0, 0.0]


def test_round_off_within_1e_12_of_0_and_1_is_cleaned_and_nothing_else():
    assert ROUND_OFF == 1e-12
    noisy = [-1.0 + 3e-16, 1.54e-15, -1.24e-15, 1.0 - 1e-13, -0.0]
    cleaned = clean_round_off(noisy)
    assert cleaned == [-1.0, 0.0, 0.0, 1.0, 0.0]
    assert all(math.copysign(1.0, c) == 1.0 for c in cleaned[1:])  # no -0.0 left
    genuine = [2e-12, -0.999999999998, 1.000000000002, 0.025, 0.7071067811865476]
    assert clean_round_off(genuine) == genuine


def test_every_geometric_entry_of_a_pair_is_cleaned():
    data = {"joint": "fixed", "axis": {"point": [0.025, 1e-15, -2e-16], "direction": [-1.0 + 2e-16, 1.5e-15, 0.0]},
            "plane": {"point": [1e-14, 0.5, 0.0], "normal": [0.0, -1e-15, 1.0 - 1e-16]},
            "center": [3e-15, 0.1, 0.2], "relative": {"position": [0.0, 5e-13, 0.3],
                                                       "orientation": [1e-16, 0.0, 0.0, 1.0 - 1e-15]},
            "limits": {"translation": [1e-15, 0.02]}, "dof": 0}
    cleaned = clean_geometry(data)
    assert cleaned["axis"] == {"point": [0.025, 0.0, 0.0], "direction": [-1.0, 0.0, 0.0]}
    assert cleaned["plane"] == {"point": [0.0, 0.5, 0.0], "normal": [0.0, 0.0, 1.0]}
    assert cleaned["center"] == [0.0, 0.1, 0.2]
    assert cleaned["relative"] == {"position": [0.0, 0.0, 0.3], "orientation": [0.0, 0.0, 0.0, 1.0]}
    assert cleaned["limits"] == data["limits"] and cleaned["dof"] == 0  # ranges are not geometry: untouched
    assert data["axis"]["direction"][0] == -1.0 + 2e-16  # the input is not modified


def test_help_states_the_round_off_cleaning(capsys):
    with pytest.raises(SystemExit):
        main(["analyze", "--help"])
    assert "within 1e-12 of 0, 1 or -1" in capsys.readouterr().out


def test_peg_in_hole_and_hinge_are_revolute(capsys):
    [peg] = analyze_json(capsys, EXAMPLES / "peg_in_hole.yaml")
    assert peg["joint"] == "revolute" and peg["axis"]["point"][:2] == pytest.approx([0.1, 0.05], abs=1e-12)
    [hinge] = analyze_json(capsys, EXAMPLES / "hinge.yaml")
    assert hinge["joint"] == "revolute" and hinge["weak"] == ["closed"]
    assert hinge["axis"]["point"][:2] == pytest.approx([1.0, 0.5], abs=1e-7)
    assert hinge["limits"]["rotation"] == pytest.approx([0.0, 3.141592653589793])


def test_text_output_names_joint_classes_and_parameters(capsys):
    assert main(["analyze", str(EXAMPLES / "fig1_weak.yaml")]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "r1 -> r2: prismatic  rotation R4  translation T2  DOF 1"
    assert "  axis      point [0.025, 0, 0] m, direction [-1, 0, 0]" in out
    assert "  weak      cc (positioning aids, not in the joint)" in out


def write(tmp_path, text: str) -> Path:
    path = tmp_path / "scene.yaml"
    path.write_text(text, encoding="utf-8")
    return path


GOOD_FEATURES = """\
features:
  f1: {part: p1, plane: {point: [0, 0, 0], normal: [0, 0, 1]}}
  f2: {part: p2, plane: {point: [0, 0, 0], normal: [0, 0, -1]}}
  f3: {part: p2, plane: {point: [0, 0, 0.5], normal: [0, 0, -1]}}
"""


def test_conflict_is_a_result_with_exit_1_and_valid_json(capsys, tmp_path):
    path = write(tmp_path, GOOD_FEATURES + "constraints:\n  m1: {type: mate, a: f1, b: f2}\n  m2: {type: mate, a: f1, b: f3}\n")
    assert main(["analyze", str(path), "--json"]) == 1
    captured = capsys.readouterr()
    [pair] = json.loads(captured.out)
    conflicts = [f for f in pair["findings"] if f["kind"] == "conflict"]
    assert [sorted(f["constraints"]) for f in conflicts] == [["m1", "m2"]]
    assert pair["ok"] is False and captured.err == ""


def test_redundant_constraint_is_reported_in_text(capsys, tmp_path):
    path = write(tmp_path, GOOD_FEATURES + "constraints:\n"
                                           "  m1: {type: mate, a: f1, b: f2}\n"
                                           "  p: {type: parallel, a: f1, b: f3}\n")
    assert main(["analyze", str(path)]) == 0
    out = capsys.readouterr().out
    assert "redundant: constraint 'p' is redundant" in out


BAD_FILES = {
    "unknown feature": (GOOD_FEATURES + "constraints:\n  c3: {type: mate, a: f1, b: b9}\n",
                        "constraint 'c3': unknown feature 'b9'"),
    "unknown type": (GOOD_FEATURES + "constraints:\n  c3: {type: weld, a: f1, b: f2}\n",
                     "constraint 'c3': unknown type 'weld'"),
    "unknown part": ("parts:\n  p1: {}\nfeatures:\n  f1: {part: p7, point: [0, 0, 0]}\n",
                     "feature 'f1': unknown part 'p7'"),
    "zero normal": ("features:\n  f1: {part: p1, plane: {point: [0, 0, 0], normal: [0, 0, 0]}}\n",
                    "feature 'f1' normal: expected a non-zero direction"),
    "zero direction": ("features:\n  f1: {part: p1, axis: {point: [0, 0, 0], direction: [0, 0, 0]}}\n",
                       "feature 'f1' direction: expected a non-zero direction"),
    "nan": ("features:\n  f1: {part: p1, point: [0, .nan, 0]}\n", "feature 'f1' point: expected a finite number"),
    "nan pose": ("parts:\n  p1: {position: [0, 0, .inf]}\n", "part 'p1' position: expected a finite number"),
    "zero quaternion": ("parts:\n  p1: {orientation: [0, 0, 0, 0]}\n",
                        "part 'p1' orientation: expected a non-zero quaternion"),
    "malformed yaml": ("features: {f1: [1, 2\n", "malformed YAML at line"),
    "list of constraints": ("constraints:\n  - {type: mate, a: f1, b: f2}\n",
                            "constraints: expected a mapping from constraint name to constraint, got a list"),
    "wrong kinds": (GOOD_FEATURES.replace("plane: {point: [0, 0, 0], normal: [0, 0, 1]}", "point: [0, 0, 0]")
                    + "constraints:\n  c1: {type: mate, a: f1, b: f2}\n",
                    "constraint 'c1': type 'mate' needs features plane/plane, got point 'f1' and plane 'f2'"),
    "weak not bool": (GOOD_FEATURES + "constraints:\n  c1: {type: mate, a: f1, b: f2, weak: maybe}\n",
                      "constraint 'c1': 'weak' must be true or false, got 'maybe'"),
    "offset on insert": ("features:\n  x1: {part: p1, axis: {point: [0,0,0], direction: [0,0,1]}}\n"
                         "  x2: {part: p2, axis: {point: [0,0,0], direction: [0,0,1]}}\n"
                         "constraints:\n  c1: {type: insert, a: x1, b: x2, offset: 0.1}\n",
                         "constraint 'c1': offset is not defined for type 'insert'"),
    "unknown key": ("features:\n  f1: {part: p1, point: [0, 0, 0], colour: red}\n",
                    "feature 'f1': unknown key 'colour'"),
    "two geometries": ("features:\n  f1: {part: p1, point: [0, 0, 0], plane: {point: [0,0,0], normal: [0,0,1]}}\n",
                       "feature 'f1': expected exactly one of point, axis, plane"),
    "top level list": ("- 1\n- 2\n", "the file: expected a mapping, got a list"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_input_gives_one_error_line_naming_the_culprit(case, capsys, tmp_path):
    text, message = BAD_FILES[case]
    path = write(tmp_path, text)
    assert main(["analyze", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"virdas analyze: error: {path}: ")
    assert message in lines[0]


def test_missing_file_gives_one_error_line(capsys, tmp_path):
    missing = tmp_path / "nope.yaml"
    assert main(["analyze", str(missing), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == f"virdas analyze: error: {missing}: no such file\n"


def test_bad_tolerance_is_rejected(capsys):
    assert main(["analyze", str(EXAMPLES / "fig1.yaml"), "--tol-distance", "-1"]) == 2
    assert capsys.readouterr().err == "virdas analyze: error: --tol-distance: expected a positive number, got -1.0\n"


def test_empty_file_has_nothing_to_analyse(capsys, tmp_path):
    path = write(tmp_path, "")
    assert main(["analyze", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []


def test_a_scene_file_is_analyzed_from_its_assembly_sections(capsys):
    """Scenes share the assembly schema's features and constraints: `virdas analyze` takes them too."""
    import json
    from pathlib import Path

    scene = Path(__file__).resolve().parents[2] / "scenes" / "mechanism.yaml"
    main(["analyze", str(scene), "--json"])
    pairs = {(item["parent"], item["child"]): item["joint"] for item in json.loads(capsys.readouterr().out)}
    assert pairs[("column", "arm")] == "revolute"
    assert pairs[("base", "ball")] == "sphere_plane"
    assert pairs[("base", "roller")] == "cylinder_plane"
    assert len(set(pairs.values())) >= 7
