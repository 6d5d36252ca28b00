"""STEP import on files the tests make with OCP: faces, exact parameters, mass properties, relations, joints, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from virdas_ros.cad.collision import PYBULLET_MESH_MARGIN_M
from virdas_ros.cad.importer import ImportSettings, analyze_step, import_step
from virdas_ros.cad.occ import read_step
from virdas_ros.cli.main import main
from virdas_ros.core.errors import CadError
from virdas_ros.core.relations import load_assembly_or_scene
from virdas_ros.physics.scene_loader import load_scene

STEEL = 7850.0


def one_part(path, **options):
    (part,) = analyze_step(path, ImportSettings(**options))
    return part


def rel(a, b):
    return abs(a - b) / abs(b)


def planes_by_normal(part) -> dict[tuple, list]:
    out: dict[tuple, list] = {}
    for feature in part.analysis.features:
        if feature.kind == "plane":
            out.setdefault(tuple(np.round(feature.direction, 12) + 0.0), []).append(feature)
    return out


def test_a_box_has_six_planes_with_outward_normals_and_its_closed_form_mass_properties(step_files):
    part = one_part(step_files["box"])
    assert part.analysis.face_counts() == {"plane": 6}
    a, b, c = 0.020, 0.030, 0.040
    planes = planes_by_normal(part)
    assert len(planes) == 6
    for axis, half in enumerate((a / 2, b / 2, c / 2)):
        for sign in (1.0, -1.0):
            normal = tuple(sign * np.eye(3)[axis] + 0.0)
            (plane,) = planes[normal]
            assert abs(plane.point[axis] - sign * half) < 1e-9  # outward: the face lies on the normal's side
    mass = STEEL * a * b * c
    assert rel(part.mass_kg, mass) < 1e-6 and part.density_source == "--density"
    assert np.allclose(part.analysis.com_m, 0.0, atol=1e-12)
    expected = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    assert np.all(np.abs(part.inertia_kg_m2 - expected) <= 1e-6 * np.abs(expected).max())
    assert part.collision.method == "box"
    assert part.collision.entry["size"] == pytest.approx([20.0, 30.0, 40.0], abs=1e-6)


def test_a_cylinder_is_a_pin_with_its_exact_axis_radius_and_mass_from_the_step_material(step_files):
    part = one_part(step_files["cylinder"])
    assert part.analysis.face_counts() == {"cylinder": 1, "plane": 2}
    (pin,) = [f for f in part.analysis.features if f.kind == "axis"]
    assert pin.role == "pin" and abs(pin.radius_m - 0.005) < 1e-9
    assert np.allclose(pin.direction, [0, 0, 1], atol=1e-9) and np.allclose(pin.point, 0.0, atol=1e-9)
    ends = planes_by_normal(part)
    assert abs(ends[(0.0, 0.0, 1.0)][0].point[2] - 0.015) < 1e-9 and abs(ends[(0.0, 0.0, -1.0)][0].point[2] + 0.015) < 1e-9
    assert ends[(0.0, 0.0, 1.0)][0].capture_radius_m == pytest.approx(0.005, abs=1e-9)
    r, h = 0.005, 0.030
    mass = 2700.0 * np.pi * r * r * h
    assert part.density_source == "STEP material" and rel(part.mass_kg, mass) < 1e-6
    inertia = np.diag(part.inertia_kg_m2)
    assert rel(inertia[0], mass * (3 * r * r + h * h) / 12) < 1e-6 and rel(inertia[2], mass * r * r / 2) < 1e-6
    assert part.collision.method == "cylinder" and part.collision.entry["radius"] == pytest.approx(5.0, abs=1e-9)


def test_a_box_with_a_blind_hole_has_a_hole_axis_a_bottom_and_pieces_that_keep_the_hole_open(step_files):
    part = one_part(step_files["blind_hole"])
    assert part.analysis.face_counts() == {"plane": 7, "cylinder": 1}
    (hole,) = [f for f in part.analysis.features if f.kind == "axis"]
    assert hole.role == "hole" and abs(hole.radius_m - 0.0052) < 1e-9
    assert np.allclose(hole.direction, [0, 0, 1], atol=1e-9) and np.allclose(hole.point, [0, 0, 0.015], atol=1e-9)
    assert hole.capture_radius_m == pytest.approx(0.005 + 0.02, abs=1e-9)  # half the depth plus the lead-in
    up = planes_by_normal(part)[(0.0, 0.0, 1.0)]
    bottom = next(p for p in up if abs(p.point[2] - 0.010) < 1e-9)
    top = next(p for p in up if abs(p.point[2] - 0.020) < 1e-9)
    assert bottom.capture_radius_m == pytest.approx(0.0052, abs=1e-9)
    assert hole.ends == {bottom.name: 1, top.name: -1}
    box_v, hole_v = 0.06 * 0.06 * 0.02, np.pi * 0.0052 ** 2 * 0.01
    assert rel(part.analysis.volume_m3, box_v - hole_v) < 1e-6
    com_z = (box_v * 0.01 - hole_v * 0.015) / (box_v - hole_v)
    assert abs(part.analysis.com_m[2] - com_z) < 1e-9
    izz = STEEL * (box_v * (0.06 ** 2 + 0.06 ** 2) / 12 - hole_v * 0.0052 ** 2 / 2)
    assert rel(part.inertia_kg_m2[2, 2], izz) < 1e-6
    choice = part.collision
    assert choice.method == "brep_pieces" and len(choice.pieces_m) >= 16
    # PyBullet pads each convex piece by its 1 mm mesh margin: the padded pieces leave the hole open
    # to its radius minus the chord sag, more than the 5 mm peg needs.
    free_m = 0.0052 - choice.hole_sag_m - 1e-6
    ring = np.array([[free_m * np.cos(t), free_m * np.sin(t), z] for t in np.linspace(0, 2 * np.pi, 90, endpoint=False)
                     for z in np.linspace(0.0105, 0.0195, 7)])
    for points in choice.pieces_m:
        equations = ConvexHull(points).equations
        clearance_m = np.max(ring @ equations[:, :3].T + equations[:, 3], axis=1)  # a lower bound of the distance
        assert np.all(clearance_m > PYBULLET_MESH_MARGIN_M)
    assert free_m > 0.005


@pytest.mark.parametrize("name, relations, joint", [
    ("seated", {"insert__block_hole1__peg_pin1": ("insert", "block_hole1", "peg_pin1"),
                "mate__block_plane7__peg_plane2": ("mate", "block_plane7", "peg_plane2")}, "revolute"),
    ("through", {"insert__plate_hole1__pin_pin1": ("insert", "plate_hole1", "pin_pin1")}, "cylindrical"),
    ("shoulder", {"insert__plate_hole1__pin_pin1": ("insert", "plate_hole1", "pin_pin1"),
                  "mate__plate_plane3__pin_plane1": ("mate", "plate_plane3", "pin_plane1")}, "revolute"),
    ("ball", {"spherical__socket_socket1__ball_ball1": ("coincident", "socket_socket1", "ball_ball1")}, "spherical"),
])
def test_suggested_relations_and_the_joint_the_dof_analysis_gives_them(step_files, tmp_path, name, relations, joint):
    result = import_step(step_files[name], tmp_path / f"{name}.yaml")
    got = {key: (c["type"], c["a"], c["b"]) for key, c in result.scene["constraints"].items()}
    assert got == relations
    (analysed,) = load_assembly_or_scene(tmp_path / f"{name}.yaml").analyze()
    assert analysed.joint == joint and analysed.ok and not analysed.findings


def test_an_assembly_keeps_its_placements_and_its_part_frames(step_files, tmp_path):
    result = import_step(step_files["seated"], tmp_path / "seated.yaml", ImportSettings(fixed=("block",)))
    block, peg = result.scene["parts"]
    assert block["fixed"] is True and "fixed" not in peg
    assert peg["pose"]["position"] == pytest.approx([0.0, 0.0, 0.025], abs=1e-12)
    assert peg["com"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)  # the peg's own frame: its centre
    hole = result.scene["features"]["block_hole1"]
    assert hole["role"] == "hole" and hole["radius"] == pytest.approx(0.0052, abs=1e-12)


def test_the_generated_scene_loads_with_its_meshes_and_the_relations_can_be_left_out(step_files, tmp_path):
    import_step(step_files["beside"], tmp_path / "beside.yaml", ImportSettings(fixed=("block",)))
    loaded = load_scene(tmp_path / "beside.yaml")
    peg = loaded.part("peg")
    assert rel(peg.mass_kg, STEEL * np.pi * 0.005 ** 2 * 0.03) < 1e-6
    assert len(loaded.part("block").spec.collision.mesh_paths) >= 16
    assert loaded.part("block").mesh.is_watertight
    bare = import_step(step_files["beside"], tmp_path / "bare.yaml", ImportSettings(relations="none"))
    assert bare.scene["constraints"] == {} and len(bare.scene["features"]) == 11


def test_the_placement_beside_the_block_still_suggests_the_insert_and_the_seat(step_files, tmp_path):
    result = import_step(step_files["beside"], None)
    assert set(result.scene["constraints"]) == {"insert__block_hole1__peg_pin1", "mate__block_plane7__peg_plane2"}


@pytest.mark.parametrize("name, message", [
    ("open_shell", "OPEN_SHELL 'lid' is an open shell; expected a solid"),
    ("wire_only", "the file holds no solid (only edges)"),
])
def test_files_without_a_solid_are_refused_naming_the_entity(step_files, name, message):
    with pytest.raises(CadError) as error:
        read_step(step_files[name])
    assert str(step_files[name]) in str(error.value) and message in str(error.value)


def test_unreadable_empty_truncated_and_zero_volume_files_give_one_line_errors(step_files, tmp_path):
    cases = {}
    cases["missing"] = (tmp_path / "missing.step", "no such STEP file")
    (tmp_path / "empty.step").write_bytes(b"")
    cases["empty"] = (tmp_path / "empty.step", "the file is empty")
    (tmp_path / "random.step").write_bytes(np.random.default_rng(7).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    cases["random"] = (tmp_path / "random.step", "not a STEP file")
    text = step_files["seated"].read_text()
    (tmp_path / "truncated.step").write_text(text[: len(text) // 2])
    cases["truncated"] = (tmp_path / "truncated.step", "not a readable STEP file")
    box = step_files["box"].read_text()
    import re

    flat = re.sub(r"CARTESIAN_POINT\('([^']*)',\(([^,]+),([^,]+),([^)]+)\)\)", r"CARTESIAN_POINT('\1',(\2,\3,0.))", box)
    (tmp_path / "flat.step").write_text(flat)
    cases["zero volume"] = (tmp_path / "flat.step", "MANIFOLD_SOLID_BREP 'box': the solid has zero volume")
    for label, (path, message) in cases.items():
        with pytest.raises(CadError) as error:
            analyze_step(path)
        text = str(error.value)
        assert text.startswith(str(path)) and message in text and "\n" not in text, (label, text)


def test_the_command_writes_a_scene_and_reports_bad_input_in_one_line(step_files, tmp_path, capsys):
    out = tmp_path / "scene.yaml"
    assert main(["scene", "from-step", str(step_files["beside"]), "-o", str(out), "--fixed", "block",
                 "--density", "2700", "--units", "m"]) == 0
    assert "insert__block_hole1__peg_pin1" in capsys.readouterr().out
    assert "units: m\n" in out.read_text() and (tmp_path / "meshes" / "scene" / "block.obj").is_file()
    assert main(["scene", "from-step", str(tmp_path / "nope.step"), "-o", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert error == f"virdas scene: error: {tmp_path / 'nope.step'}: no such STEP file"
    assert main(["scene", "from-step", str(step_files["box"]), "-o", str(out), "--fixed", "lid"]) == 2
    assert "--fixed names no part 'lid'" in capsys.readouterr().err


def test_a_crash_of_open_cascade_in_the_import_is_a_one_line_error(step_files, monkeypatch):
    import os
    import signal

    import virdas_ros.cad.importer as importer

    # Open CASCADE's STEP translator segfaults on some malformed files (the fuzz test found such
    # files); the forked child that does the import dies the same way here.
    monkeypatch.setattr(importer, "_analyze_step", lambda *_: os.kill(os.getpid(), signal.SIGSEGV))
    with pytest.raises(CadError) as error:
        analyze_step(step_files["box"])
    assert str(error.value) == (f"{step_files['box']}: Open CASCADE crashed reading the file (exit code -11); "
                                f"the STEP data is malformed")


def test_the_python_api_imports_no_rclpy():
    import subprocess
    import sys

    code = ("import sys, virdas_ros.cad.importer, virdas_ros.cli.scene; "
            "sys.exit(1 if any(m == 'rclpy' or m.startswith('rclpy.') for m in sys.modules) else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_the_shipped_scene_is_what_the_importer_makes_of_the_shipped_step_file(tmp_path):
    import yaml

    from virdas_ros.cad.importer import ImportSettings as Settings

    scenes = Path(__file__).resolve().parents[2] / "scenes"
    fresh = import_step(scenes / "cad" / "peg_in_block.step", tmp_path / "peg_in_block.yaml", Settings(fixed=("block",)))
    assert yaml.safe_load((scenes / "peg_in_block.yaml").read_text()) == fresh.scene  # else: tools/make_step_scene.py
