"""Geometric mode with interference in the engine: a part moved by the hand stops at contact, slides along it,
keeps to its joint."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from virdas_ros.core.errors import PhysicsError
from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.scene_loader import load_scene

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"
PEG_HALF_LENGTH_M = 0.015
HOLE_BOTTOM_M = 0.010


def two_boxes(scene_builder):
    """A fixed 100 mm cube at the origin and a free 20 mm cube 100 mm along x (a 40 mm gap).

    Box collision shapes: Bullet's hulls carry a 1 mm margin each, which would stop the box 2 mm short.
    """
    return scene_builder([
        {"name": "wall", "extents": [0.1, 0.1, 0.1], "fixed": True, "collision": {"shape": "box"}},
        {"name": "box", "extents": [0.02, 0.02, 0.02], "mass_kg": 0.1, "pose": {"position": [0.1, 0.0, 0.0]},
         "collision": {"shape": "box"}},
    ])


def push(engine, part, translation_m, steps, rotation_rad=(0.0, 0.0, 0.0)):
    for _ in range(steps):
        engine.command_displacement(part, np.asarray(translation_m) / steps, np.asarray(rotation_rad) / steps)
        assert engine.step().ok


def box_overlap_m(engine) -> float:
    """How far the 20 mm box's face has gone past the wall's (the wall face at x = 50 mm)."""
    return 0.05 - (engine.com2world("box")[0, 3] - 0.01)


def test_a_box_pushed_into_a_wall_stops_at_contact_and_the_step_that_would_enter_is_reported(scene_builder):
    engine = BulletEngine(two_boxes(scene_builder), mode="geometric")
    blocked = []
    for _ in range(200):  # 60 mm towards the wall, 0.3 mm a step: 20 mm into it if nothing stopped the box
        engine.command_displacement("box", [-0.0003, 0.0, 0.0], [0.0, 0.0, 0.0])
        assert engine.step().ok
        blocked.append(engine.blocked())
        assert box_overlap_m(engine) <= 0.5e-3
    # within the tolerance as Bullet measures depths (to a micrometre), however long the push
    assert 0.0 <= box_overlap_m(engine) <= engine.interference_tolerance_m + 1e-6
    first = next(k for k, b in enumerate(blocked) if b)
    assert 130 <= first <= 134  # the 40 mm gap closed at 0.3 mm a step
    assert set(blocked[first]) == {"box"} and set(blocked[first]["box"]) == {"wall"}
    assert all(b == {} or set(b) == {"box"} for b in blocked)
    # Bullet's own query agrees: within the tolerance
    assert engine.penetration("box", engine.com2world("box")[:3, 3], [0, 0, 0, 1]).get("wall", 0.0) <= 1e-4 + 1e-9
    engine.close()


def test_without_interference_the_box_passes_into_the_wall(scene_builder):
    engine = BulletEngine(two_boxes(scene_builder), mode="geometric", interference=False)
    push(engine, "box", [-0.06, 0.0, 0.0], 200)
    assert box_overlap_m(engine) == pytest.approx(0.02, abs=1e-9)
    assert engine.blocked() == {}
    engine.close()


def test_a_box_pushed_slantwise_into_a_wall_slides_along_it(scene_builder):
    engine = BulletEngine(two_boxes(scene_builder), mode="geometric")
    push(engine, "box", [-0.06, 0.03, 0.0], 200)
    position_m = engine.com2world("box")[:3, 3]
    assert 0.0 <= box_overlap_m(engine) <= 0.5e-3
    assert position_m[1] == pytest.approx(0.03, abs=2e-4)  # the sideways motion was not lost at the stop
    engine.close()


def test_a_part_that_starts_inside_another_may_leave_it_but_not_go_deeper(scene_builder):
    engine = BulletEngine(two_boxes(scene_builder), mode="geometric")
    state = engine.get_state()
    positions_m = state.positions_m.copy()
    positions_m[1] = [0.058, 0.0, 0.0]  # 2 mm inside
    engine.set_state(dataclasses.replace(state, positions_m=positions_m))
    push(engine, "box", [-0.001, 0.0, 0.0], 10)
    assert box_overlap_m(engine) == pytest.approx(0.002, abs=1e-6)
    push(engine, "box", [0.0, 0.005, 0.0], 10)  # along it, as deep: allowed
    assert engine.com2world("box")[1, 3] == pytest.approx(0.005, abs=1e-6)
    push(engine, "box", [0.004, 0.0, 0.0], 10)  # out of it
    assert engine.com2world("box")[0, 3] == pytest.approx(0.062, abs=1e-6)
    engine.close()


def test_a_turning_part_stops_at_contact_too(scene_builder):
    """A 100 mm bar on a revolute joint swung into a post: it stops when its end reaches the post."""
    engine = BulletEngine(scene_builder([
        {"name": "post", "extents": [0.02, 0.02, 0.1], "fixed": True, "pose": {"position": [0.04, 0.06, 0.0]},
         "collision": {"shape": "box"}},
        {"name": "bar", "extents": [0.1, 0.01, 0.01], "mass_kg": 0.1, "pose": {"position": [0.05, 0.0, 0.0]},
         "collision": {"shape": "box"}},
    ]), mode="geometric")
    engine.add_joint(JointDef.make("hinge", "revolute", "world", "bar", axis_point_m=[0, 0, 0], axis_direction=[0, 0, 1]))
    push(engine, "bar", [0.0, 0.0, 0.0], 300, rotation_rad=[0.0, 0.0, 1.5])
    angle_rad = float(np.arctan2(engine.com2world("bar")[1, 0], engine.com2world("bar")[0, 0]))
    # the bar's front face (y = +5 mm in its frame) reaches the post's face (x = 30 mm) at about 0.6 rad
    assert 0.45 < angle_rad < 0.75
    assert engine.penetration("bar", engine.com2world("bar")[:3, 3], engine.com_state("bar")[1]).get("post", 0.0) <= 1.1e-4
    error_m, error_rad = engine.joint_errors()["hinge"]
    assert error_m < 1e-6 and error_rad < 1e-6  # still on its hinge
    engine.close()


def peg_above_hole(engine, offset_m=(0.0, 0.0), height_m=0.005):
    state = engine.get_state()
    positions_m = state.positions_m.copy()
    positions_m[state.names.index("peg")] = [offset_m[0], offset_m[1], 0.020 + height_m + PEG_HALF_LENGTH_M]
    engine.set_state(dataclasses.replace(state, positions_m=positions_m))


@pytest.mark.parametrize("joint", [False, True])
def test_a_peg_pushed_down_its_hole_seats_on_the_bottom_instead_of_entering_the_block(joint):
    """0.2 mm radial clearance: the peg slides in (on the insert's cylindrical joint or free, 0.1 mm
    off the axis) and stops on the hole's bottom, 10 mm short of where the hand pushes it."""
    engine = BulletEngine(load_scene(SCENES_DIR / "peg_in_hole.yaml"), mode="geometric")
    peg_above_hole(engine, offset_m=(0.0, 0.0) if joint else (1e-4, 0.0))
    if joint:
        engine.add_joint(JointDef.make("block__peg", "cylindrical", "block", "peg", axis_point_m=[0, 0, 0.02],
                                       axis_direction=[0, 0, 1]))
    push(engine, "peg", [0.0, 0.0, -0.025], 500)
    bottom_m = engine.com2world("peg")[2, 3] - PEG_HALF_LENGTH_M
    assert bottom_m == pytest.approx(HOLE_BOTTOM_M, abs=0.2e-3)
    assert bottom_m >= HOLE_BOTTOM_M - engine.interference_tolerance_m - 1e-6
    engine.close()


def test_parts_a_joint_keeps_apart_are_not_checked_against_each_other():
    """The seat's revolute joint switches the peg-block contacts off: turning the seated peg is not blocked."""
    engine = BulletEngine(load_scene(SCENES_DIR / "peg_in_hole.yaml"), mode="geometric")
    peg_above_hole(engine, height_m=-0.010)  # seated
    engine.add_joint(JointDef.make("block__peg", "revolute", "block", "peg", axis_point_m=[0, 0, 0.02],
                                   axis_direction=[0, 0, 1]))
    push(engine, "peg", [0.0, 0.0, 0.0], 20, rotation_rad=[0.0, 0.0, 0.5])
    assert engine.blocked() == {}
    assert engine.part_states()[1].quaternion_xyzw[2] == pytest.approx(np.sin(0.25), abs=1e-6)
    engine.close()


def test_the_penetration_query_leaves_the_part_where_it_is_and_rejects_a_bad_pose(scene_builder):
    engine = BulletEngine(two_boxes(scene_builder), mode="geometric")
    before = engine.com2world("box").copy()
    depths = engine.penetration("box", [0.055, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    assert depths["wall"] == pytest.approx(0.005, abs=1e-4)
    assert np.array_equal(engine.com2world("box"), before)
    assert engine.penetration("box", before[:3, 3], [0.0, 0.0, 0.0, 1.0]) == {}
    with pytest.raises(PhysicsError, match="quaternion"):
        engine.penetration("box", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, float("nan")])
    with pytest.raises(PhysicsError, match="unknown part"):
        engine.penetration("ghost", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(PhysicsError, match="interference_tolerance_m"):
        BulletEngine(two_boxes(scene_builder), mode="geometric", interference_tolerance_m=-1.0)
    engine.close()
