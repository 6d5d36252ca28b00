"""A part a fixed joint holds to a fixed part is static in Bullet while the joint lasts (a weld),
and moves again, with its mass, when the joint goes."""

from __future__ import annotations

import numpy as np
import pybullet

from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.engine import BulletEngine


def stack_scene(scene_builder):
    return scene_builder([
        {"name": "base", "extents": [0.2, 0.2, 0.02], "fixed": True},
        {"name": "block", "extents": [0.05, 0.05, 0.05], "mass_kg": 0.4, "pose": {"position": [0.0, 0.0, 0.2]}},
        {"name": "cap", "extents": [0.03, 0.03, 0.03], "mass_kg": 0.1, "pose": {"position": [0.0, 0.0, 0.3]}},
        {"name": "loose", "extents": [0.03, 0.03, 0.03], "mass_kg": 0.1, "pose": {"position": [0.3, 0.0, 0.3]}},
    ], gravity_m_s2=[0.0, 0.0, -9.81])


def fixed(parent: str, child: str) -> JointDef:
    return JointDef.make(f"{parent}__{child}", "fixed", parent, child)


def test_a_part_fixed_to_a_fixed_part_and_one_fixed_to_it_are_static_while_held(scene_builder):
    engine = BulletEngine(stack_scene(scene_builder))
    try:
        engine.set_joints([fixed("base", "block"), fixed("block", "cap")])
        assert engine.welded_parts == ("block", "cap")
        start = {s.name: s.position_m.copy() for s in engine.part_states()}
        engine.apply_wrench("block", [0.0, 5.0, 10.0], [0.0, 0.0, 0.1])
        assert engine.step(200).ok
        states = {s.name: s for s in engine.part_states()}
        for name in ("block", "cap"):
            np.testing.assert_array_equal(states[name].position_m, start[name])
            assert not states[name].fixed and states[name].constrained  # published as the scene has it
            np.testing.assert_array_equal(states[name].linear_m_s, 0.0)
        assert states["loose"].position_m[2] < start["loose"][2] - 0.05  # falling: not welded
        # the same joints again (as the constraint manager sends them each update): accepted, nothing changes
        changes = engine.set_joints([fixed("base", "block"), fixed("block", "cap")])
        assert (changes.added, changes.changed, changes.removed) == ((), (), ())
    finally:
        engine.close()


def test_a_part_fixed_to_a_moving_part_is_not_welded(scene_builder):
    engine = BulletEngine(stack_scene(scene_builder))
    try:
        engine.set_joints([fixed("block", "cap")])
        assert engine.welded_parts == ()
        start = engine.part_states()[1].position_m.copy()
        assert engine.step(100).ok
        assert engine.part_states()[1].position_m[2] < start[2] - 0.01  # the pair falls together
    finally:
        engine.close()


def test_removing_the_joint_gives_the_part_its_mass_back_and_it_falls(scene_builder):
    engine = BulletEngine(stack_scene(scene_builder))
    try:
        block = engine.bodies[engine.index_of("block")].body_id
        mass_kg, _, inertia = pybullet.getDynamicsInfo(block, -1, physicsClientId=engine.client)[:3]
        engine.set_joints([fixed("base", "block"), fixed("block", "cap")])
        engine.set_joints([fixed("block", "cap")])
        assert engine.welded_parts == ()
        restored_kg, _, restored_inertia = pybullet.getDynamicsInfo(block, -1, physicsClientId=engine.client)[:3]
        assert restored_kg == mass_kg and restored_inertia == inertia
        start = engine.part_states()[1].position_m.copy()
        assert engine.step(100).ok
        assert engine.part_states()[1].position_m[2] < start[2] - 0.01
    finally:
        engine.close()
