"""Pairs in the Bullet engine: pairs that can never touch are not collision-checked, and the scene's
per-pair friction model, coefficient and restitution are what Bullet applies and the records carry."""

from __future__ import annotations

import math

import numpy as np
import pybullet

from virdas_ros.core.contacts import FRICTION_COULOMB, FRICTION_INFINITE, FRICTION_NONE
from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.engine import BulletEngine

GRAVITY = [0.0, 0.0, -9.81]


def box(name, position, extents=(0.04, 0.04, 0.04), **extra):
    return {"name": name, "extents": list(extents), "mass_kg": 0.1, "collision": "box", "pose": {"position": list(position)},
            **extra}


def slider(name, y):
    return {"name": f"j_{name}", "type": "prismatic", "parent": "world", "child": name,
            "axis_point": [0.0, y, 0.02], "axis_direction": [1.0, 0.0, 0.0]}


def test_sliders_on_parallel_rails_apart_are_not_checked_and_one_freed_is_again(scene_builder):
    # a, b on rails 50 mm apart (40 mm boxes: never touch); c on a's rail; d free
    parts = [box("a", [0.0, 0.0, 0.02]), box("b", [0.1, 0.05, 0.02]), box("c", [0.3, 0.0, 0.02]), box("d", [0.0, 0.2, 0.02])]
    scene = scene_builder(parts, ground=True, gravity_m_s2=GRAVITY, sleeping=True,
                          joints=[slider("a", 0.0), slider("b", 0.05), slider("c", 0.0)])
    engine = BulletEngine(scene)
    assert engine.filtered_pairs == {("a", "b"): ("reach",), ("b", "c"): ("reach",)}
    engine.set_joints([j for name, j in engine.joints.items() if name != "j_b"])
    assert engine.filtered_pairs == {}


def test_a_filtered_pair_makes_no_contact_even_when_boxes_overlap(scene_builder):
    # rails 43 mm apart: the 40 mm boxes' broadphase boxes overlap, their shapes never meet
    parts = [box("a", [0.0, 0.0, 0.02]), box("b", [0.0, 0.043, 0.02])]
    engine = BulletEngine(scene_builder(parts, ground=True, gravity_m_s2=GRAVITY, sleeping=True,
                                        joints=[slider("a", 0.0), slider("b", 0.043)]))
    assert ("a", "b") in engine.filtered_pairs
    ids = [body.body_id for body in engine.bodies]
    engine.step()
    assert pybullet.getContactPoints(ids[0], ids[1], physicsClientId=engine.client) == ()


def test_a_bounded_stroke_keeps_two_sliders_on_one_rail_apart(scene_builder):
    parts = [box("a", [0.0, 0.0, 0.02]), box("b", [0.2, 0.0, 0.02])]
    near = [dict(slider("a", 0.0), translation_range_m=[-0.05, 0.05]), dict(slider("b", 0.0), translation_range_m=[-0.05, 0.05])]
    far = [dict(slider("a", 0.0), translation_range_m=[-0.05, 0.1]), dict(slider("b", 0.0), translation_range_m=[-0.1, 0.05])]
    engine = BulletEngine(scene_builder(parts, ground=True, joints=near, sleeping=True))
    assert ("a", "b") in engine.filtered_pairs
    assert ("a", "b") not in BulletEngine(scene_builder(parts, ground=True, joints=far, sleeping=True)).filtered_pairs
    # the strokes widened at runtime (new joint specs, same anchors): the pair is checked again
    widened = [JointDef.make(j.name, j.type, j.parent, j.child, axis_point_m=j.axis_point_m, axis_direction=j.axis_direction,
                             translation_range_m=(-0.1, 0.1)) for j in engine.joints.values()]
    assert engine.set_joints(widened).changed == ("j_a", "j_b")
    assert ("a", "b") not in engine.filtered_pairs


def test_the_scene_can_switch_a_pair_off(scene_builder):
    parts = [box("a", [0.0, 0.0, 0.02]), box("b", [0.0, 0.0, 0.07])]
    engine = BulletEngine(scene_builder(parts, ground=True, gravity_m_s2=GRAVITY,
                                        contact_pairs=[{"a": "a", "b": "b", "collide": False}]))
    assert engine.filtered_pairs == {("a", "b"): ("scene",)}
    for _ in range(300):
        engine.step()
    assert engine.part2world("b")[2, 3] < 0.03  # fell through a onto the ground


def test_two_overlapping_fixed_parts_are_never_paired_by_bullet(scene_builder):
    parts = [box("a", [0.0, 0.0, 0.02], fixed=True), box("b", [0.01, 0.0, 0.02], fixed=True)]
    engine = BulletEngine(scene_builder(parts, ground=True))
    engine.contacts(refresh=True)
    assert pybullet.getContactPoints(physicsClientId=engine.client) == ()


def slide(scene_builder, pairs, friction_model="coulomb", mu=0.5, speed_m_s=1.0, seconds=0.1):
    """A block launched along the ground: its speed after ``seconds`` and its contact records."""
    parts = [box("block", [0.0, 0.0, 0.02], friction=mu, friction_model=friction_model)]
    engine = BulletEngine(scene_builder(parts, ground={"friction": 1.0}, gravity_m_s2=GRAVITY, contact_pairs=pairs))
    for _ in range(50):
        engine.step()
    engine.set_state(engine.get_state().__class__(engine.time, ("block",), engine.get_state().positions_m,
                                                  engine.get_state().quaternions_xyzw, np.array([[speed_m_s, 0.0, 0.0]]),
                                                  np.zeros((1, 3))))
    for _ in range(int(seconds / engine.timestep)):
        engine.step()
    return engine.part_states()[0].linear_m_s[0], engine.contacts().records


def test_a_pair_coefficient_overrides_the_parts_and_the_records_carry_it(scene_builder):
    speed, records = slide(scene_builder, None)  # block 0.5 x ground 1.0
    assert math.isclose(speed, 1.0 - 0.5 * 9.81 * 0.1, abs_tol=0.02)
    assert records and all(r.friction_model == FRICTION_COULOMB and math.isclose(r.friction_coefficient, 0.5) for r in records)
    speed, records = slide(scene_builder, [{"a": "block", "b": "world", "friction": 0.2}])
    assert math.isclose(speed, 1.0 - 0.2 * 9.81 * 0.1, abs_tol=0.02)
    assert records and all(r.friction_model == FRICTION_COULOMB and math.isclose(r.friction_coefficient, 0.2, rel_tol=1e-6)
                           for r in records)


def test_pair_friction_models_none_and_infinite(scene_builder):
    speed, records = slide(scene_builder, [{"a": "world", "b": "block", "friction_model": "none"}])
    assert math.isclose(speed, 1.0, abs_tol=1e-3)
    assert records and all(r.friction_model == FRICTION_NONE and r.friction_coefficient == 0.0 for r in records)
    speed, records = slide(scene_builder, [{"a": "world", "b": "block", "friction_model": 1}], speed_m_s=0.2)
    assert abs(speed) < 0.05  # stuck: at most the Bullet clamp's 10 g of deceleration, stopped within 2 ms
    assert records and all(r.friction_model == FRICTION_INFINITE for r in records)


def test_a_pair_restitution_sets_the_bounce_and_the_records_carry_it(scene_builder):
    def bounce(pairs, restitution=0.0):
        parts = [box("ball", [0.0, 0.0, 0.2], restitution=restitution)]
        engine = BulletEngine(scene_builder(parts, ground={"restitution": 1.0}, gravity_m_s2=GRAVITY, contact_pairs=pairs))
        peak, hit, records = 0.0, False, ()
        for _ in range(600):
            engine.step()
            z = engine.part2world("ball")[2, 3]
            velocity = engine.part_states()[0].linear_m_s[2]
            if velocity > 0.0 and z > 0.03:
                hit = True
                peak = max(peak, z)
            current = engine.contacts().records
            records = current or records
        return peak if hit else 0.0, records

    assert bounce(None)[0] == 0.0  # restitution 0 x 1
    peak, records = bounce([{"a": "ball", "b": "world", "restitution": 0.5}])
    # the bounce of parts whose own values combine to 0.5 (Bullet's box bounce is below e^2 of the drop)
    assert peak > 0.03 and math.isclose(peak, bounce(None, restitution=0.5)[0], rel_tol=1e-6)
    assert records and all(math.isclose(r.restitution, 0.5, rel_tol=1e-6) for r in records)


def test_two_parts_on_the_ground_touching_each_other_get_their_pair_value_exactly(scene_builder):
    parts = [box("a", [0.0, 0.0, 0.02], friction=0.4), box("b", [0.0401, 0.0, 0.02], friction=0.6)]
    engine = BulletEngine(scene_builder(parts, ground={"friction": 0.8}, gravity_m_s2=GRAVITY,
                                        contact_pairs=[{"a": "a", "b": "b", "friction": 0.05}]))
    for _ in range(20):
        engine.apply_wrench("a", [1.0, 0.0, 0.0], np.zeros(3))
        engine.step()
    assert math.isclose(engine.pair_surface("a", "b")[1], 0.05, rel_tol=1e-6)
    assert math.isclose(engine.pair_surface("a", "world")[1], 0.4 * 0.8, rel_tol=1e-6)
    assert math.isclose(engine.pair_surface("b", "world")[1], 0.6 * 0.8, rel_tol=1e-6)
