"""The hand's input on the engine: held wrenches and springs with their timeouts, geometric goals, drag lines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.testing.imports import modules_loaded_by
from virdas_ros.core.coupling import HandSpring
from virdas_ros.physics.hand_input import HandInput, spring_elapsed_s, usable_stiffness



class FakeEngine:
    """Just what HandInput calls, recording every input it is given."""

    def __init__(self, mode: str = "physical", timestep: float = 1e-3) -> None:
        self.mode, self.timestep, self.time = mode, timestep, 0.0
        self.poses = {"peg": np.eye(4)}
        self.velocities = {"peg": (np.zeros(3), np.zeros(3))}
        self.calls: list[tuple] = []

    def com2world(self, part: str) -> np.ndarray:
        return self.poses[part].copy()

    def com_state(self, part: str):
        pose = self.poses[part]
        return pose[:3, 3].copy(), Rotation.from_matrix(pose[:3, :3]).as_quat(), *self.velocities[part]

    def apply_wrench(self, part, force_n, torque_nm):
        self.calls.append(("wrench", part, np.asarray(force_n), np.asarray(torque_nm)))

    def command_displacement(self, part, translation_m, rotation_rad):
        self.calls.append(("displace", part, np.asarray(translation_m), np.asarray(rotation_rad)))


def hand(engine: FakeEngine, **options) -> HandInput:
    settings = {"wrench_timeout_s": 0.2, "spring_timeout_s": 1.0, "spring_extrapolate": True,
                "geometric_stiffness": (100.0, 1.0), "geometric_time_constant_s": 0.05, **options}
    return HandInput(engine, **settings)


def spring(stamp_s: float, target_m=(0.0, 0.0, 0.02), velocity_m_s=(0.0, 0.0, 0.0)) -> HandSpring:
    return HandSpring.validated("peg", stamp_s, target_m, [0.0, 0.0, 0.0, 1.0], 50.0, 0.5, 1.5, 0.01,
                                velocity_m_s, [0.0, 0.0, 0.0], [0.0, 0.0, 0.3])


def test_a_wrench_is_applied_as_held_until_its_timeout():
    engine = FakeEngine()
    held = hand(engine)
    held.take_wrench("peg", np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.1]))
    assert held.holds("peg") and held.apply(0.0) == []
    (kind, part, force_n, torque_nm), = engine.calls
    assert (kind, part) == ("wrench", "peg")  # at the COM, in the scene frame, as it came
    np.testing.assert_allclose(force_n, [1.0, 0.0, 0.0], rtol=0, atol=0)
    np.testing.assert_allclose(torque_nm, [0.0, 0.0, 0.1], rtol=0, atol=0)
    engine.time = 0.2  # just at the timeout: still held
    held.apply(0.0)
    assert len(engine.calls) == 2
    engine.time = 0.2 + 1e-6
    held.apply(0.0)
    assert len(engine.calls) == 2 and not held.holds("peg")


def test_in_geometric_mode_a_wrench_moves_the_part_toward_its_goal_from_the_grasp_pose():
    engine = FakeEngine("geometric")
    held = hand(engine)
    held.take_wrench("peg", np.array([1.0, 0.0, 0.0]), np.zeros(3))  # 1 N at 100 N/m: 10 mm along x
    engine.poses["peg"][0, 3] = 0.004  # the part has gone 4 mm since
    held.take_wrench("peg", np.array([1.0, 0.0, 0.0]), np.zeros(3))  # the goal stays measured from the grasp
    held.apply(0.0)
    (kind, part, translation_m, rotation_rad), = engine.calls
    assert kind == "displace"
    np.testing.assert_allclose(translation_m, [0.02 * (0.010 - 0.004), 0.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(rotation_rad, np.zeros(3), rtol=0, atol=1e-15)
    goal_m, _ = held.targets["peg"]
    np.testing.assert_allclose(goal_m, [0.010, 0.0, 0.0], rtol=0, atol=1e-15)
    held.release_wrenches()  # the next wrench is a new grasp, measured from where the part is then
    assert held.wrenches == {} and held.goals == {} and held.grasp_poses == {}
    held.take_wrench("peg", np.array([1.0, 0.0, 0.0]), np.zeros(3))
    np.testing.assert_allclose(held.goals["peg"][0], [0.014, 0.0, 0.0], rtol=0, atol=1e-15)


def test_the_spring_wins_over_wrenches_and_is_evaluated_on_the_state_now():
    engine = FakeEngine()
    held = hand(engine)
    held.take_wrench("peg", np.array([5.0, 0.0, 0.0]), np.zeros(3))
    held.spring_seen = True
    held.take_spring(spring(0.0))
    engine.time = 0.01
    assert held.apply(0.0) == []
    (kind, part, force_n, torque_nm), = engine.calls  # the wrench is not applied
    assert (kind, part) == ("wrench", "peg")
    # F = Cf (target - x) + carried, the part at rest at the origin: 50 N/m * 20 mm + 0.3 N
    np.testing.assert_allclose(force_n, [0.0, 0.0, 50.0 * 0.02 + 0.3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(torque_nm, np.zeros(3), rtol=0, atol=1e-12)


def test_a_spring_older_than_its_timeout_lets_go_and_says_so():
    engine = FakeEngine()
    held = hand(engine, spring_timeout_s=0.25)
    held.spring_seen = True
    held.take_spring(spring(0.0))
    engine.time = 0.3
    assert held.apply(0.0) == ["peg"]
    assert engine.calls == [] and held.springs == {} and not held.holds("peg")


def test_the_spring_s_target_moves_on_with_the_hand_since_its_stamp_on_this_clock():
    engine = FakeEngine("geometric")
    held = hand(engine)
    held.spring_seen = True
    held.take_spring(spring(10.02, velocity_m_s=(0.1, 0.0, 0.0)))  # stamped on the scene clock
    engine.time = 0.05
    held.apply(10.0)  # scene time now 10.05: 30 ms since the stamp
    target_m, _ = held.targets["peg"]
    np.testing.assert_allclose(target_m, [0.1 * 0.03, 0.0, 0.02], rtol=0, atol=1e-12)
    (kind, _, translation_m, _), = engine.calls
    assert kind == "displace"
    np.testing.assert_allclose(translation_m, 0.02 * target_m, rtol=0, atol=1e-15)


@pytest.mark.parametrize("scene_now_s, expected_s", [(10.03, 0.03), (9.99, 0.5), (12.0, 0.5)])
def test_the_time_since_a_spring_is_by_its_stamp_when_on_this_clock_else_its_age(scene_now_s, expected_s):
    assert spring_elapsed_s(scene_now_s, 10.0, 0.5, 1.0) == pytest.approx(expected_s, abs=1e-12)


def test_a_rolled_back_part_is_let_go_and_a_controller_s_unusable_stiffness_ignored():
    engine = FakeEngine()
    held = hand(engine)
    held.take_wrench("peg", np.ones(3), np.zeros(3))
    held.take_spring(spring(0.0))
    held.drop(["peg", "other"])
    assert held.wrenches == {} and held.springs == {}
    for force, torque in ((math.nan, 1.0), (200.0, 0.0), (-1.0, 1.0), (200.0, math.inf)):
        assert not usable_stiffness(force, torque)
        held.use_spring_stiffness(force, torque)
    assert held.geometric_stiffness == (100.0, 1.0)
    held.use_spring_stiffness(200.0, 2.0)
    assert held.geometric_stiffness == (200.0, 2.0)


def test_the_drag_lines_run_from_the_com_by_the_wrench_s_displacement_or_to_the_spring_s_target():
    engine = FakeEngine()
    engine.poses["peg"][:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    engine.poses["peg"][:3, 3] = [0.1, 0.0, 0.0]
    held = hand(engine)
    held.take_wrench("peg", np.array([2.0, 0.0, 0.0]), np.zeros(3))  # scene frame, whatever the part's yaw
    (start_m, end_m), = held.drag_lines_m()
    np.testing.assert_allclose(start_m, [0.1, 0.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(end_m, [0.12, 0.0, 0.0], rtol=0, atol=1e-15)
    held.release_all()
    held.take_spring(spring(0.0))
    (start_m, end_m), = held.drag_lines_m()
    np.testing.assert_allclose(end_m, [0.0, 0.0, 0.02], rtol=0, atol=0)


def test_the_modules_import_neither_rclpy_nor_an_engine():
    assert modules_loaded_by(["virdas_ros.physics.hand_input", "virdas_ros.physics.interference_report"],
                             ("pybullet", "rclpy")) == []


def pose_ns(k: int) -> int:
    return 1_700_000_000_000_000_000 + k * 10_000_000  # epoch stamps every 10 ms: a float second cannot hold them


def hand_pose(k: int, x_m: float) -> tuple[int, np.ndarray, np.ndarray]:
    return pose_ns(k), np.array([x_m, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0])


def test_a_hand_pose_moves_the_held_spring_on_and_the_controllers_spring_of_it_brings_nothing_new():
    engine = FakeEngine()
    held = hand(engine, follow_hand_pose=True)
    assert not held.take_hand_pose(*hand_pose(0, 0.30))  # nothing held
    assert held.take_spring(spring(pose_ns(0) * 1e-9), pose_ns(0))  # the grasp's spring, at pose 0
    engine.time = 0.004
    assert held.take_hand_pose(*hand_pose(1, 0.31))  # 10 mm along x: the target follows at once
    (moved, received_s), = held.springs.values()
    np.testing.assert_allclose(moved.target_position_m, [0.01, 0.0, 0.02], rtol=0, atol=1e-15)
    np.testing.assert_allclose(moved.hand_linear_velocity_m_s, [1.0, 0.0, 0.0], rtol=1e-9)  # 10 mm in 10 ms
    assert received_s == 0.0  # a silent controller is still timed from its own spring
    assert moved.force_stiffness_n_per_m == 50.0 and moved.stamp_s == pytest.approx(pose_ns(1) * 1e-9, abs=1e-6)
    assert not held.take_hand_pose(*hand_pose(1, 0.31))  # the same pose again
    # The controller's spring of pose 1 comes after: held as it came (its gains), nothing new to step for.
    assert not held.take_spring(spring(pose_ns(1) * 1e-9, target_m=(0.01, 0.0, 0.02)), pose_ns(1))
    assert held.springs["peg"][1] == 0.004
    # Pose 3 comes before the spring of pose 2: that spring is moved on to pose 3 as it is taken.
    assert held.take_hand_pose(*hand_pose(2, 0.32)) and held.take_hand_pose(*hand_pose(3, 0.33))
    assert not held.take_spring(spring(pose_ns(2) * 1e-9, target_m=(0.02, 0.0, 0.02)), pose_ns(2))
    np.testing.assert_allclose(held.springs["peg"][0].target_position_m, [0.03, 0.0, 0.02], rtol=0, atol=1e-15)
    held.release_all()
    assert not held.take_hand_pose(*hand_pose(4, 0.34)) and held.springs == {}


def test_a_hand_pose_moves_no_spring_whose_own_pose_was_not_heard_nor_one_from_an_old_time_base():
    engine = FakeEngine()
    held = hand(engine, follow_hand_pose=True)
    held.take_hand_pose(*hand_pose(5, 0.30))
    assert held.take_spring(spring(pose_ns(4) * 1e-9), pose_ns(4))  # its pose was lost on the way here
    assert not held.take_hand_pose(*hand_pose(6, 0.31))
    np.testing.assert_allclose(held.springs["peg"][0].target_position_m, [0.0, 0.0, 0.02], rtol=0, atol=0)
    held.take_hand_pose(*hand_pose(7, 0.31))
    held.take_spring(spring(pose_ns(7) * 1e-9), pose_ns(7))
    # The tracker restarts on a new time base: its poses are older than the spring; nothing moves until the
    # controller sends a spring on the new base.
    assert not held.take_hand_pose(*hand_pose(1, 0.50)) and not held.take_hand_pose(*hand_pose(2, 0.51))
    np.testing.assert_allclose(held.springs["peg"][0].target_position_m, [0.0, 0.0, 0.02], rtol=0, atol=0)
    assert held.take_spring(spring(pose_ns(2) * 1e-9), pose_ns(2)) is False  # older than the pose acted on ...
    held.release_all()  # ... so the controller lets go (a new time base ends the grasp) and grasps again
    assert held.take_spring(spring(pose_ns(2) * 1e-9), pose_ns(2))
    assert held.take_hand_pose(*hand_pose(3, 0.52))
    np.testing.assert_allclose(held.springs["peg"][0].target_position_m, [0.01, 0.0, 0.02], rtol=0, atol=1e-12)


def test_hand_poses_keep_no_spring_past_its_timeout_and_move_nothing_unless_asked():
    engine = FakeEngine()
    held = hand(engine, follow_hand_pose=True)
    held.spring_seen = True
    held.take_hand_pose(*hand_pose(0, 0.30))
    held.take_spring(spring(pose_ns(0) * 1e-9), pose_ns(0))
    for k in range(1, 150):  # the tracker goes on, the controller is silent
        engine.time = k * 0.01
        held.take_hand_pose(*hand_pose(k, 0.30))
        held.apply(0.0)
    assert held.springs == {}  # let go 1 s after the controller's spring, whatever the poses did
    assert not held.take_hand_pose(*hand_pose(150, 0.30))
    still = hand(FakeEngine())  # follow_hand_pose off: poses are remembered, never acted on
    still.take_hand_pose(*hand_pose(0, 0.30))
    assert still.take_spring(spring(pose_ns(0) * 1e-9), pose_ns(0))
    assert not still.take_hand_pose(*hand_pose(1, 0.40))
    np.testing.assert_allclose(still.springs["peg"][0].target_position_m, [0.0, 0.0, 0.02], rtol=0, atol=0)
    assert still.take_spring(spring(pose_ns(1) * 1e-9), pose_ns(1))  # each newer spring is new
