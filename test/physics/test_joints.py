"""Every joint type of Table 1, both joint designs: dragged by wrenches, the relative motion stays in the free motion."""

from __future__ import annotations

import numpy as np
import pytest

from virdas_ros.core.joint_motion import JOINT_DOF, JointDef, anchor_frame_world, equality_rows
from virdas_ros.physics.engine import BulletEngine

CHILD_AT = np.array([0.0, 0.0, 0.5])


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def joint_of(joint_type: str, parent: str, **ranges) -> JointDef:
    geometry = {
        "fixed": {},
        "revolute": {"axis_point_m": CHILD_AT, "axis_direction": _unit([0.3, 0.2, 1.0])},
        "prismatic": {"axis_point_m": CHILD_AT, "axis_direction": _unit([1.0, 0.2, 0.0])},
        "cylindrical": {"axis_point_m": CHILD_AT + [0.02, 0, 0], "axis_direction": _unit([0.3, 0.2, 1.0])},
        "spherical": {"center_m": CHILD_AT + [0.05, 0.0, 0.0]},
        "planar": {"plane_point_m": CHILD_AT - [0, 0, 0.02], "plane_normal": [0.0, 0.0, 1.0]},
        "cylinder_plane": {"axis_point_m": CHILD_AT, "axis_direction": [1.0, 0.0, 0.0],
                           "plane_point_m": CHILD_AT - [0, 0, 0.02], "plane_normal": [0.0, 0.0, 1.0]},
        "sphere_plane": {"center_m": CHILD_AT, "plane_normal": _unit([0.0, 0.3, 1.0])},
    }[joint_type]
    return JointDef.make(f"{parent}__child", joint_type, parent, "child", **geometry, **ranges)


def two_part_scene(scene_builder):
    return scene_builder([
        {"name": "base", "extents": [0.2, 0.2, 0.02], "mass_kg": 1.0, "pose": {"position": [0.0, 0.0, 0.45]}},
        {"name": "child", "extents": [0.1, 0.06, 0.04], "mass_kg": 0.2, "pose": {"position": CHILD_AT.tolist()}},
    ])


def relative_errors(engine: BulletEngine, joint: JointDef, anchor2parent, anchor2child):
    """Joint violation measured from the parts' public poses: (translation [m], rotation [rad], coordinates)."""
    parent2world = np.eye(4) if joint.parent == "world" else engine.part2world(joint.parent)
    parent_anchor = parent2world @ anchor2parent
    child_anchor = engine.part2world(joint.child) @ anchor2child
    errors, rows = equality_rows(joint.type, parent_anchor, child_anchor)
    rotation = np.any(rows[:, :3] != 0, axis=1)
    return (float(np.max(np.abs(errors[~rotation]), initial=0.0)), float(np.max(np.abs(errors[rotation]), initial=0.0)),
            parent_anchor, child_anchor)


TOLERANCES = {"projection": (1e-6, 1e-5), "chain": (3e-3, 3e-2)}


@pytest.mark.parametrize("design", ["projection", "chain"])
@pytest.mark.parametrize("parent", ["world", "base"])
@pytest.mark.parametrize("joint_type", list(JOINT_DOF))
def test_dragged_part_moves_only_within_the_joint(scene_builder, rng, design, parent, joint_type):
    engine = BulletEngine(two_part_scene(scene_builder), joint_design=design)
    joint = joint_of(joint_type, parent)
    anchor2world = anchor_frame_world(joint, engine.com2world("child")[:3, 3])
    parent2world = np.eye(4) if parent == "world" else engine.part2world(parent)
    anchor2parent = np.linalg.inv(parent2world) @ anchor2world
    anchor2child = np.linalg.inv(engine.part2world("child")) @ anchor2world
    child2parent_start = np.linalg.inv(parent2world) @ engine.part2world("child")
    engine.add_joint(joint)
    worst_m = worst_rad = 0.0
    for _block in range(10):
        force = rng.normal(size=3) * 0.6
        torque = rng.normal(size=3) * 0.01
        for _ in range(40):
            engine.apply_wrench("child", force, torque)
            if parent != "world":
                engine.apply_wrench(parent, -force, -torque)
            result = engine.step()
            assert result.ok, result.message
        error_m, error_rad, _, _ = relative_errors(engine, joint, anchor2parent, anchor2child)
        worst_m, worst_rad = max(worst_m, error_m), max(worst_rad, error_rad)
    tolerance_m, tolerance_rad = TOLERANCES[design]
    assert worst_m < tolerance_m and worst_rad < tolerance_rad, (worst_m, worst_rad)
    parent2world = np.eye(4) if parent == "world" else engine.part2world(parent)
    child2parent = np.linalg.inv(parent2world) @ engine.part2world("child")
    moved_m = np.linalg.norm(child2parent[:3, 3] - child2parent_start[:3, 3])
    turned = np.arccos(np.clip((np.trace(child2parent[:3, :3] @ child2parent_start[:3, :3].T) - 1) / 2, -1, 1))
    if joint_type == "fixed":
        assert moved_m < tolerance_m and turned < tolerance_rad
    else:
        assert moved_m + 0.05 * turned > 5e-3, "the free motion did not happen"
    engine.close()


@pytest.mark.parametrize("design", ["projection", "chain"])
def test_revolute_range_holds_under_a_steady_torque(scene_builder, design):
    engine = BulletEngine(two_part_scene(scene_builder), joint_design=design)
    joint = joint_of("revolute", "world", rotation_range_rad=(-0.2, 0.3))
    engine.add_joint(joint)
    for _ in range(600):
        engine.apply_wrench("child", [0, 0, 0], 0.02 * joint.axis_direction)
        assert engine.step().ok
    assert engine.joint_coordinates(joint.name)["rotation_rad"] == pytest.approx(0.3, abs=0.02)
    engine.close()


@pytest.mark.parametrize("design", ["projection", "chain"])
def test_prismatic_stroke_holds(scene_builder, design):
    engine = BulletEngine(two_part_scene(scene_builder), joint_design=design)
    joint = joint_of("prismatic", "base", translation_range_m=(-0.01, 0.02))
    engine.add_joint(joint)
    for _ in range(500):
        engine.apply_wrench("child", 2.0 * joint.axis_direction, [0, 0, 0])
        assert engine.step().ok
    assert engine.joint_coordinates(joint.name)["translation_m"] == pytest.approx(0.02, abs=1e-3)
    engine.close()


@pytest.mark.parametrize("design", ["projection", "chain"])
def test_one_sided_stroke_with_an_infinite_bound(scene_builder, design):
    engine = BulletEngine(two_part_scene(scene_builder), joint_design=design)
    joint = joint_of("prismatic", "world", translation_range_m=(-np.inf, 0.01))
    engine.add_joint(joint)
    for _ in range(300):
        engine.apply_wrench("child", 2.0 * joint.axis_direction, [0, 0, 0])
        assert engine.step().ok
    assert engine.joint_coordinates(joint.name)["translation_m"] == pytest.approx(0.01, abs=1e-3)
    engine.close()
