"""Idle parts asleep in the Bullet engine: when they sleep, what wakes them, and that a sleeping part is left alone."""

from __future__ import annotations

import numpy as np

from virdas_ros.core.joint_motion import JointDef
from virdas_ros.core.scene import SleepSpec
from virdas_ros.physics.engine import BulletEngine

GRAVITY = [0.0, 0.0, -9.81]
SLEEP = {"enabled": True, "after_s": 0.2}


def boxes(scene_builder, xs, sleeping=SLEEP, **top):
    parts = [{"name": f"box{k}", "extents": [0.04, 0.04, 0.04], "mass_kg": 0.1, "collision": "box",
              "pose": {"position": [x, 0.0, 0.02]}} for k, x in enumerate(xs)]
    return scene_builder(parts, ground=True, gravity_m_s2=GRAVITY, sleeping=sleeping, **top)


def run(engine, seconds, before=None):
    for _ in range(int(round(seconds / engine.timestep))):
        if before is not None:
            before()
        assert engine.step().ok


def test_a_resting_part_falls_asleep_and_is_then_left_exactly_where_it_is(scene_builder):
    engine = BulletEngine(boxes(scene_builder, [0.0]))
    run(engine, 0.1)
    assert engine.asleep_parts == ()  # still settling: not yet still for after_s
    run(engine, 0.3)
    assert engine.asleep_parts == ("box0",)
    state = engine.part_states()[0]
    assert np.array_equal(state.linear_m_s, np.zeros(3)) and np.array_equal(state.angular_rad_s, np.zeros(3))
    before = engine.part2world("box0")
    run(engine, 1.0)
    assert np.array_equal(engine.part2world("box0"), before)
    assert abs(before[2, 3] - 0.02) < 1e-4


def test_a_wrench_wakes_a_sleeping_part_and_moves_it(scene_builder):
    engine = BulletEngine(boxes(scene_builder, [0.0]))
    run(engine, 0.5)
    assert engine.asleep_parts == ("box0",)
    run(engine, 0.2, before=lambda: engine.apply_wrench("box0", [0.0, 0.0, 2.0], np.zeros(3)))  # 2 N up, 0.98 N weight
    assert engine.asleep_parts == ()
    assert engine.part2world("box0")[2, 3] > 0.02 + 0.5 * (2.0 / 0.1 - 9.81) * 0.2 ** 2 * 0.9


def test_an_awake_part_pushed_into_a_sleeping_one_wakes_it_and_moves_it(scene_builder):
    # 0.3 m apart: not linked by Bullet's broadphase (0.02 m widening each), so box1 sleeps alone
    engine = BulletEngine(boxes(scene_builder, [0.0, 0.3]))
    run(engine, 0.5)
    assert engine.asleep_parts == ("box0", "box1")
    start = engine.part2world("box1")[:3, 3].copy()
    woke_at = None
    for _k in range(1500):
        engine.apply_wrench("box0", [0.4, 0.0, 0.0], np.zeros(3))
        assert engine.step().ok
        if woke_at is None and "box1" not in engine.asleep_parts:
            woke_at = engine.part2world("box0")[0, 3]
    assert woke_at is not None
    # woken before the touch (box0's front at 0.28 m) as its broadphase box reached box1's
    assert 0.3 - 0.04 - 0.04 - 1e-3 < woke_at < 0.3 - 0.04
    assert engine.part2world("box1")[0, 3] - start[0] > 0.01


def test_parts_on_a_joint_sleep_together_and_a_new_joint_wakes_them(scene_builder):
    engine = BulletEngine(boxes(scene_builder, [0.0, 0.5]))
    run(engine, 0.5)
    assert engine.asleep_parts == ("box0", "box1")
    hinge = JointDef.make("box0__box1", "prismatic", "box0", "box1", axis_point_m=[0.5, 0.0, 0.02],
                          axis_direction=[1.0, 0.0, 0.0])
    engine.add_joint(hinge)
    assert engine.asleep_parts == ()
    run(engine, 0.5)
    assert engine.asleep_parts == ("box0", "box1")
    # a wrench on one wakes the other through the joint
    engine.apply_wrench("box1", [0.0, 0.0, 0.0], [0.0, 0.0, 0.01])
    assert engine.asleep_parts == ()


def test_a_sleeping_part_is_not_moved_by_the_joint_projection(scene_builder):
    parts = [{"name": "slider", "extents": [0.04, 0.04, 0.04], "mass_kg": 0.1, "collision": "box",
              "pose": {"position": [0.0, 0.0, 0.02]}}]
    scene = scene_builder(parts, ground=True, gravity_m_s2=GRAVITY, sleeping=SLEEP,
                          joints=[{"name": "rail", "type": "prismatic", "parent": "world", "child": "slider",
                                   "axis_point": [0.0, 0.0, 0.02], "axis_direction": [1.0, 0.0, 0.0]}])
    engine = BulletEngine(scene)
    run(engine, 0.5)
    assert engine.asleep_parts == ("slider",)
    # a pose off the joint's line: an awake part would be projected back onto it at the next step
    engine._states.positions[0] += [0.0, 1e-3, 0.0]
    kept = engine._states.positions[0].copy()
    run(engine, 0.05)
    assert np.array_equal(engine._states.positions[0], kept)
    engine.wake(["slider"])
    run(engine, 0.005)
    assert abs(engine._states.positions[0][1]) < 1e-6


def test_without_sleeping_nothing_sleeps_and_the_steps_are_those_of_the_default_engine(scene_builder):
    scene = boxes(scene_builder, [0.0, 0.06], sleeping=None)
    default, explicit = BulletEngine(scene), BulletEngine(scene, sleeping=SleepSpec(enabled=False))
    for engine in (default, explicit):
        run(engine, 1.0)
    assert default.asleep_parts == () and default.filtered_pairs == {}
    assert np.array_equal(default.get_state().positions_m, explicit.get_state().positions_m)
    assert np.array_equal(default.get_state().linear_m_s, explicit.get_state().linear_m_s)


def test_restoring_a_state_wakes_every_part(scene_builder):
    engine = BulletEngine(boxes(scene_builder, [0.0]))
    state = engine.get_state()
    run(engine, 0.5)
    assert engine.asleep_parts == ("box0",)
    engine.set_state(state)
    assert engine.asleep_parts == ()
