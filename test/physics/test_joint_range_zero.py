"""Ranges sent with a configuration (a JointSpec's child2parent) are measured from it, wherever the joint forms."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.engine import BulletEngine

CHILD_AT = np.array([0.0, 0.0, 0.5])
AXIS = np.array([0.0, 0.0, 1.0])


def two_part_scene(scene_builder):
    return scene_builder([
        {"name": "base", "extents": [0.2, 0.2, 0.02], "mass_kg": 1.0, "fixed": True, "pose": {"position": [0.0, 0.0, 0.45]}},
        {"name": "child", "extents": [0.1, 0.06, 0.04], "mass_kg": 0.2, "pose": {"position": CHILD_AT.tolist()}},
    ])


def hinge(engine: BulletEngine, derived_at_rad: float, rotation_range_rad) -> JointDef:
    """A revolute joint base -> child on the child's z axis whose ranges are measured from the child
    turned by ``derived_at_rad`` about it (where a constraint manager would have derived it)."""
    turned = np.eye(4)
    turned[:3, :3] = Rotation.from_rotvec(derived_at_rad * AXIS).as_matrix()
    child2world = engine.part2world("child")
    child2world_there = np.eye(4)
    child2world_there[:3, :3] = turned[:3, :3] @ child2world[:3, :3]
    child2world_there[:3, 3] = child2world[:3, 3]
    child2parent = np.linalg.inv(engine.part2world("base")) @ child2world_there
    joint = JointDef.make("base__child", "revolute", "base", "child", axis_point_m=CHILD_AT, axis_direction=AXIS,
                          rotation_range_rad=rotation_range_rad)
    return dataclasses.replace(joint, child2parent=child2parent)


def turn_against_the_stop(engine: BulletEngine, torque_nm: float, steps: int = 800) -> float:
    for _ in range(steps):
        engine.apply_wrench("child", [0.0, 0.0, 0.0], [0.0, 0.0, torque_nm])
        assert engine.step().ok
    return engine.joint_coordinates("base__child")["rotation_rad"]


@pytest.mark.parametrize("design", ["projection", "chain"])
def test_a_joint_formed_away_from_its_configuration_keeps_the_ranges_where_they_were_measured(scene_builder, design):
    engine = BulletEngine(two_part_scene(scene_builder), joint_design=design)
    # Derived with the child turned 0.5 rad on (too far to snap): [-1.0, 0.3] from there is [-0.5, 0.8] from here.
    engine.set_joints([hinge(engine, 0.5, (-1.0, 0.3))])
    assert engine.joints["base__child"].rotation_range_rad == pytest.approx((-0.5, 0.8), abs=1e-9)
    tolerance_rad = 1e-3 if design == "projection" else 0.02  # the chain's PyBullet limits give a little
    assert turn_against_the_stop(engine, 0.02) == pytest.approx(0.8, abs=tolerance_rad)
    assert turn_against_the_stop(engine, -0.02) == pytest.approx(-0.5, abs=tolerance_rad)
    engine.close()


def test_new_ranges_on_kept_anchors_are_moved_to_them(scene_builder):
    engine = BulletEngine(two_part_scene(scene_builder))
    engine.set_joints([JointDef.make("base__child", "revolute", "base", "child", axis_point_m=CHILD_AT,
                                     axis_direction=AXIS, rotation_range_rad=(-1.0, 1.0))])
    turn_against_the_stop(engine, 0.02, steps=80)  # turned part-way, not to the stop
    now_rad = engine.joint_coordinates("base__child")["rotation_rad"]
    assert 0.1 < now_rad < 1.0
    # A spec derived here, with ranges from here: the anchors stay, the ranges move by where "here" is.
    changes = engine.set_joints([hinge(engine, 0.0, (-0.2, 0.1))])
    assert changes.changed == ("base__child",) and changes.added == ()
    assert engine.joints["base__child"].rotation_range_rad == pytest.approx((now_rad - 0.2, now_rad + 0.1), abs=1e-6)
    # The same spec again changes nothing.
    assert engine.set_joints([hinge(engine, 0.0, (-0.2, 0.1))]) == type(changes)()
    engine.close()
