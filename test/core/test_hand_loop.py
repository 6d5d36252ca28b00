"""The hand-part loop's bookkeeping: the hand-pose stamp gate, the loop-delay estimate, the glove's grasp intent."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from virdas_ros.core.errors import InputError
from virdas_ros.core.experience import ExperienceTable
from virdas_ros.core.hand_loop import GraspIntent, HandStampGate, LoopDelayEstimate
from virdas_ros.core.stiffness import StiffnessConfig, StiffnessController

MS = 1_000_000  # ns


def test_the_stamp_gate_rejects_a_stamp_going_back_or_leaping_while_a_spring_runs():
    gate = HandStampGate(tracker_timeout_s=0.25, max_stamp_jump_s=1.0)
    assert gate.check(5.0, 0, spring_running=True) is False  # nothing heard yet: any stamp
    gate.accept(5.0, 0)
    assert gate.check(5.01, 10 * MS, spring_running=True) is False
    with pytest.raises(InputError, match=r"stamp 5\.000000 s is not after the previous time 5\.000000 s"):
        gate.check(5.0, 10 * MS, spring_running=True)
    with pytest.raises(InputError, match=r"leaps 2\.000 s ahead of the previous pose, 0\.010 s after it"):
        gate.check(7.0, 10 * MS, spring_running=True)
    assert gate.check(4.0, 10 * MS, spring_running=False) is False  # no spring: a looped recording is fine


def test_after_the_tracker_timeout_a_stamp_off_the_old_base_starts_a_new_time_base():
    gate = HandStampGate(tracker_timeout_s=0.25, max_stamp_jump_s=1.0)
    gate.accept(100.0, 0)
    assert gate.check(3.0, 300 * MS, spring_running=True) is True  # back, after 0.3 s of silence
    assert gate.check(500.0, 300 * MS, spring_running=True) is True  # far ahead, after the silence
    assert gate.check(100.3, 300 * MS, spring_running=True) is False  # in step with the clock: the same base
    assert gate.heard_within_timeout(250 * MS) and not gate.heard_within_timeout(251 * MS)
    assert gate.silent_for_s(300 * MS) == pytest.approx(0.3)


def test_the_delay_estimate_is_the_largest_of_the_last_second_and_never_below_the_floor():
    delay = LoopDelayEstimate(floor_s=0.02, part_state_timeout_s=0.25, slow_warning_s=0.1)
    assert delay.estimate_s(0.0) == pytest.approx(0.02)  # no state yet: the floor
    delay.part_states_came(0.0)
    assert delay.estimate_s(0.08) == pytest.approx(0.08 + 0.01)  # age plus the states' interval
    delay.part_states_came(0.1)
    interval_s = 0.9 * 0.01 + 0.1 * 0.1  # smoothed from the 0.1 s between the two states
    assert delay.interval_s == pytest.approx(interval_s)
    assert delay.estimate_s(0.11) == pytest.approx(0.09)  # the larger estimate of 0.08 s is held
    assert delay.estimate_s(0.2) == pytest.approx(0.1 + interval_s)
    delay.part_states_came(1.0)  # 0.9 s after the last: an outage, not the states' rate
    assert delay.interval_s == pytest.approx(interval_s)
    delay.part_states_came(1.1)
    delay.part_states_came(1.2)
    assert delay.estimate_s(1.21) == pytest.approx(0.01 + delay.interval_s)  # the 0.119 s of t = 0.2 s is over a second old


def test_a_silent_physics_holds_the_estimate_from_when_the_last_state_came():
    delay = LoopDelayEstimate(floor_s=0.02, part_state_timeout_s=0.25, slow_warning_s=0.1)
    delay.part_states_came(0.0)
    delay.part_states_came(0.01)
    held_s = delay.estimate_s(0.05)
    delay.part_states_came(0.06)
    assert not delay.check_silent(0.2)
    assert delay.check_silent(0.5) and delay.silent  # the outage begins: reported once
    assert not delay.check_silent(0.6) and delay.silent
    assert delay.estimate_s(2.0) == pytest.approx(held_s)  # not the outage's age
    assert delay.part_states_came(2.1) is True and not delay.silent
    assert delay.age_s(2.2) == pytest.approx(0.1)


def test_a_slow_loop_is_reported_once_when_it_softens_the_spring_and_once_when_it_ends():
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.001))
    state = controller.grasp("r", 0.02, 1e-6, (np.zeros(3), [0, 0, 0, 1]), (np.zeros(3), [0, 0, 0, 1]), False, 0.0)
    clamped, free = _with_clamp(state, True), _with_clamp(state, False)
    delay = LoopDelayEstimate(floor_s=0.02, part_state_timeout_s=0.25, slow_warning_s=0.1)
    slow = delay.slow_loop_report("r", 0.15, clamped, 0.0)
    assert slow is not None and slow.slow and "150 ms (> 100 ms" in slow.text and delay.too_slow
    assert delay.slow_loop_report("r", 0.15, clamped, 0.0) is None
    assert delay.slow_loop_report("r", 0.15, free, 0.0).text.startswith("the hand-part loop is back to 150 ms")
    assert delay.slow_loop_report("r", 0.05, clamped, 0.0) is None and not delay.too_slow


def _with_clamp(state, active: bool):
    return dataclasses.replace(state, force=dataclasses.replace(state.force, clamp_active=active))


def test_the_grasp_intent_follows_the_glove_and_rearms_while_it_stays_closed():
    intent = GraspIntent()
    assert intent.glove(False) is None and not intent.pending
    assert intent.glove(True) == "grasp" and intent.pending
    assert intent.glove(True) is None
    intent.pending = False  # a part was taken
    intent.rearm()
    assert intent.pending  # the glove is still closed: grasp again
    assert intent.glove(False) == "release" and not intent.pending
    intent.rearm()
    assert not intent.pending


def test_the_controller_state_carries_the_hard_to_assemble_decision_and_the_hand_displacement():
    controller = StiffnessController(ExperienceTable(), StiffnessConfig(timestep_s=0.01, tuning_enabled=False))
    identity = [0.0, 0.0, 0.0, 1.0]
    state = controller.grasp("r", 1.0, 0.01, (np.zeros(3), identity), (np.zeros(3), identity), False, 0.0, max_force_n=1.0)
    assert not state.hard_to_assemble and state.commanded_displacement_m == 0.0
    assert state.mass_class == controller.table.scheme.class_index(1.0)
    command = controller.update(0.01, (np.array([0.5, 0.0, 0.0]), identity), (np.zeros(3), identity), np.zeros(6), False)
    spring_n = command.state.force.stiffness_used * 0.5
    assert command.state.hard_to_assemble == (spring_n > 1.0)
    assert command.state.commanded_displacement_m == pytest.approx(0.5)
    assert any(type(e).__name__ == "HardToAssemble" for e in command.events) == command.state.hard_to_assemble


def test_geometric_mode_measures_the_spring_from_the_grasp_pose_with_the_part_at_rest():
    config = StiffnessConfig(timestep_s=0.01).geometric_mode()
    assert (config.geometric, config.damping_ratio, config.tuning_enabled, config.clamp_enabled) == (True, 0.0, False, False)
    controller = StiffnessController(ExperienceTable(), config)
    identity = [0.0, 0.0, 0.0, 1.0]
    state = controller.grasp("r", 1.0, 0.01, (np.zeros(3), identity), (np.zeros(3), identity), False, 0.0)
    moved_part = (np.array([0.3, 0.0, 0.0]), identity)  # wherever the part is, F = Cf P0
    command = controller.update(0.01, (np.array([0.01, 0.0, 0.0]), identity), moved_part, np.full(6, 5.0), False)
    np.testing.assert_allclose(command.force_world_n, [state.force.stiffness_used * 0.01, 0.0, 0.0])
    assert math.isclose(float(np.linalg.norm(command.torque_world_nm)), 0.0, abs_tol=1e-12)
