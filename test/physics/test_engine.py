"""Engine behaviour: joints formed and removed mid-motion, geometric mode, peg insertion, rollback, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pybullet
import pytest


from virdas_ros.core.errors import PhysicsError
from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.scene_loader import load_scene

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"


def sliding_scene(scene_builder):
    return scene_builder([
        {"name": "rail", "extents": [0.4, 0.05, 0.02], "fixed": True},
        {"name": "slider", "extents": [0.05, 0.05, 0.05], "mass_kg": 0.3, "pose": {"position": [0.0, 0.0, 0.2]}},
    ])


@pytest.mark.parametrize("design", ["projection", "chain"])
def test_joint_formed_and_removed_mid_motion_keeps_the_velocity(scene_builder, design):
    engine = BulletEngine(sliding_scene(scene_builder), joint_design=design)
    state = engine.get_state()
    linear = state.linear_m_s.copy()
    linear[1] = [0.2, 0.0, 0.0]
    engine.set_state(type(state)(state.time_s, state.names, state.positions_m, state.quaternions_xyzw, linear,
                                 state.angular_rad_s))
    engine.step(20)
    before = engine.part_states()[1].linear_m_s
    engine.add_joint(JointDef.make("rail__slider", "prismatic", "rail", "slider", axis_point_m=[0, 0, 0.2],
                                   axis_direction=[1, 0, 0]))
    engine.step(1)
    during = engine.part_states()[1].linear_m_s
    engine.step(20)
    engine.remove_joint("rail__slider")
    engine.step(1)
    after = engine.part_states()[1].linear_m_s
    assert np.allclose(before, [0.2, 0, 0], atol=1e-9)
    assert np.allclose(during, before, atol=2e-3 if design == "chain" else 1e-9)
    assert np.allclose(after, during, atol=2e-3 if design == "chain" else 1e-9)
    engine.close()


@pytest.mark.parametrize("design,tolerance", [("projection", 1e-6), ("chain", 5e-3)])
def test_joint_formed_on_an_incompatible_velocity_keeps_the_free_part(scene_builder, design, tolerance):
    engine = BulletEngine(sliding_scene(scene_builder), joint_design=design)
    state = engine.get_state()
    linear = state.linear_m_s.copy()
    linear[1] = [0.2, 0.1, 0.0]
    engine.set_state(type(state)(0.0, state.names, state.positions_m, state.quaternions_xyzw, linear, state.angular_rad_s))
    engine.add_joint(JointDef.make("j", "prismatic", "rail", "slider", axis_point_m=[0, 0, 0.2], axis_direction=[1, 0, 0]))
    engine.step(1)
    assert np.allclose(engine.part_states()[1].linear_m_s, [0.2, 0.0, 0.0], atol=tolerance)
    engine.close()


@pytest.mark.parametrize("joint_type,geometry,command", [
    ("revolute", {"axis_point_m": [0, 0, 0.2], "axis_direction": [0, 0, 1]}, ([0.01, 0.0, 0.0], [0.1, 0.1, 0.3])),
    ("prismatic", {"axis_point_m": [0, 0, 0.2], "axis_direction": [1, 0, 0]}, ([0.01, 0.01, 0.0], [0.1, 0.0, 0.0])),
    ("planar", {"plane_point_m": [0, 0, 0.175], "plane_normal": [0, 0, 1]}, ([0.01, 0.01, 0.01], [0.1, 0.0, 0.2])),
    ("spherical", {"center_m": [0.02, 0, 0.2]}, ([0.01, 0.0, 0.0], [0.0, 0.2, 0.0])),
])
def test_geometric_mode_follows_the_hand_within_the_free_motion(scene_builder, joint_type, geometry, command):
    engine = BulletEngine(sliding_scene(scene_builder), mode="geometric")
    engine.add_joint(JointDef.make("j", joint_type, "rail", "slider", **geometry))
    start = engine.com2world("slider")
    for _ in range(50):
        engine.command_displacement("slider", np.array(command[0]) / 50, np.array(command[1]) / 50)
        assert engine.step().ok
    error_m, error_rad = engine.joint_errors()["j"]
    assert error_m < 1e-9 and error_rad < 1e-9
    moved = np.linalg.norm(engine.com2world("slider")[:3, 3] - start[:3, 3])
    turned = np.linalg.norm(engine.part_states()[1].quaternion_xyzw[:3])
    assert moved + turned > 1e-3
    assert np.allclose(engine.part_states()[1].linear_m_s, 0.0)
    engine.close()


def test_geometric_mode_without_joints_moves_freely(scene_builder):
    engine = BulletEngine(sliding_scene(scene_builder), mode="geometric")
    engine.command_displacement("slider", [0.01, -0.02, 0.03], [0, 0, 0])
    engine.step()
    assert np.allclose(engine.com2world("slider")[:3, 3], [0.01, -0.02, 0.23], atol=1e-12)
    engine.close()


def test_peg_goes_into_the_hole():
    """10 mm peg, 10.4 mm hole: pushed down with 1 N (plus its weight) it seats on the hole bottom."""
    engine = BulletEngine(load_scene(SCENES_DIR / "peg_in_hole.yaml"))
    peg_half_length_m = 0.015
    hole_bottom_m = 0.010
    # The scene's peg stands beside the block; start it 5 mm above the hole, on its axis.
    state = engine.get_state()
    positions_m = state.positions_m.copy()
    positions_m[state.names.index("peg")] = [0.0, 0.0, 0.020 + 0.005 + peg_half_length_m]
    engine.set_state(dataclasses.replace(state, positions_m=positions_m))
    for _ in range(1200):
        engine.apply_wrench("peg", [0.0, 0.0, -1.0], [0.0, 0.0, 0.0])
        assert engine.step().ok
    peg = engine.com2world("peg")
    assert peg[2, 3] - peg_half_length_m == pytest.approx(hole_bottom_m, abs=5e-4)
    assert np.hypot(peg[0, 3], peg[1, 3]) < 0.25e-3  # inside the clearance
    engine.close()


def test_nan_state_rolls_back_and_the_loop_goes_on(scene_builder):
    engine = BulletEngine(sliding_scene(scene_builder))
    engine.step(5)
    good = engine.get_state()
    slider = engine.bodies[1].body_id
    pybullet.resetBaseVelocity(slider, [float("nan"), 0, 0], [0, 0, 0], physicsClientId=engine.client)
    result = engine.step()
    assert result.rolled_back and not result.ok
    assert "slider" in result.message and result.parts == ("slider",)
    restored = engine.get_state()
    assert np.allclose(restored.positions_m, good.positions_m) and restored.time_s == good.time_s
    assert engine.step(3).ok
    engine.close()


def test_exploding_state_rolls_back(scene_builder):
    engine = BulletEngine(sliding_scene(scene_builder))
    engine.apply_wrench("slider", [1e6, 0, 0], [0, 0, 0])
    result = engine.step()
    assert result.rolled_back and "exploding" in result.message
    assert np.allclose(engine.part_states()[1].linear_m_s, 0.0)
    engine.close()


def test_a_state_that_keeps_failing_is_reset_to_the_scene_pose_and_time_goes_on(scene_builder):
    """A part past the guard's distance bound at speed: the last good state fails again every
    step; after a few rollbacks the part is put back where the scene started it, at rest."""
    engine = BulletEngine(sliding_scene(scene_builder))
    start = engine.part_states()[1].position_m.copy()
    # Just inside the 100 m bound, flying outwards: every step from here crosses it.
    state = engine.get_state()
    positions_m, linear_m_s = state.positions_m.copy(), state.linear_m_s.copy()
    index = state.names.index("slider")
    positions_m[index] = [99.99, 0.0, positions_m[index][2]]
    linear_m_s[index] = [50.0, 0.0, 0.0]
    engine.set_state(dataclasses.replace(state, positions_m=positions_m, linear_m_s=linear_m_s))
    results = [engine.step() for _ in range(5)]
    assert sum(r.rolled_back for r in results) >= 1
    assert results[-1].ok and engine.time > 0.0  # the loop is not stuck on one instant
    assert np.allclose(engine.part_states()[1].position_m, start, atol=1e-3)
    engine.close()


def test_nan_wrench_is_rejected_and_nothing_is_disturbed(scene_builder):
    engine = BulletEngine(sliding_scene(scene_builder))
    with pytest.raises(PhysicsError, match="slider.*non-finite"):
        engine.apply_wrench("slider", [float("nan"), 0, 0], [0, 0, 0])
    with pytest.raises(PhysicsError, match="unknown part 'ghost'"):
        engine.apply_wrench("ghost", [1, 0, 0], [0, 0, 0])
    assert engine.step().ok
    assert np.allclose(engine.part_states()[1].linear_m_s, 0.0)
    engine.close()


def test_joint_naming_an_unknown_part_is_rejected_and_the_joints_stay(scene_builder):
    engine = BulletEngine(sliding_scene(scene_builder))
    good = JointDef.make("ok", "prismatic", "rail", "slider", axis_point_m=[0, 0, 0.2], axis_direction=[1, 0, 0])
    engine.set_joints([good])
    bad = JointDef.make("bad", "revolute", "ghost", "slider", axis_point_m=[0, 0, 0], axis_direction=[0, 0, 1])
    with pytest.raises(PhysicsError, match="joint 'bad': unknown parent part 'ghost'"):
        engine.set_joints([good, bad])
    assert list(engine.joints) == ["ok"]
    engine.close()


def test_set_joints_reports_added_changed_removed(scene_builder):
    engine = BulletEngine(sliding_scene(scene_builder))
    prismatic = JointDef.make("j", "prismatic", "rail", "slider", axis_point_m=[0, 0, 0.2], axis_direction=[1, 0, 0])
    assert engine.set_joints([prismatic]).added == ("j",)
    limited = JointDef.make("j", "prismatic", "rail", "slider", axis_point_m=[0, 0, 0.2], axis_direction=[1, 0, 0],
                            translation_range_m=(-0.1, 0.1))
    assert engine.set_joints([limited]).changed == ("j",)
    assert engine.set_joints([]).removed == ("j",)
    engine.close()


@pytest.mark.parametrize("design,tolerance_m,tolerance_rad", [("projection", 1e-6, 1e-5), ("chain", 1e-3, 5e-3)])
def test_shipped_scenes_step_with_their_joints(design, tolerance_m, tolerance_rad):
    for name in ("peg_in_hole", "hinge_slider", "mechanism"):
        engine = BulletEngine(load_scene(SCENES_DIR / f"{name}.yaml"), joint_design=design)
        result = engine.step(100)
        assert result.ok, (name, result.message)
        for joint, (error_m, error_rad) in engine.joint_errors().items():
            assert error_m < tolerance_m and error_rad < tolerance_rad, (name, joint, error_m, error_rad)
        engine.close()
