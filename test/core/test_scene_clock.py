"""The physics' time: steps to a /clock on the grid, re-based absolute and jumping clocks, wall-clock steps, the resume hold."""

import math

import pytest

from virdas_ros.testing.imports import modules_loaded_by
from virdas_ros.core.scene_clock import ABSOLUTE_CLOCK_S, ClockSteps, ResumeHold, SceneClock, TickPhase, tick_chunks

H = 1e-3


def test_a_simulated_clock_near_zero_is_taken_as_it_is_and_steps_land_on_the_grid():
    clock = SceneClock(max_jump_s=1.0)
    assert clock.steps_to_clock(0.1, 0.0, H, 0) == ClockSteps(100)
    assert clock.started and clock.origin_s == 0.0
    # 0.043 / 1e-3 is 42.99999999999999 in floats: the grid tolerance keeps the 43rd step
    assert clock.steps_to_clock(0.043, 0.0, H, 0) == ClockSteps(43)
    assert clock.steps_to_clock(0.1005, 0.1, H, 100) == ClockSteps(0)  # half a step: nothing yet
    assert clock.scene_time_s(0.25) == pytest.approx(0.25)


def test_an_absolute_first_clock_is_re_based_so_that_the_engine_time_now_is_its_first_tick():
    clock = SceneClock(max_jump_s=1.0)
    first_s = 1.7e9
    assert first_s > ABSOLUTE_CLOCK_S
    assert clock.steps_to_clock(first_s, 0.0, H, 0) == ClockSteps(0)
    assert clock.origin_s == first_s
    # (0.25 s: a time a float near 1.7e9 s holds exactly; its resolution there is 2.4e-7 s)
    assert clock.steps_to_clock(first_s + 0.25, 0.0, H, 0) == ClockSteps(250)
    assert clock.scene_time_s(0.25) == pytest.approx(first_s + 0.25, abs=1e-6)


def test_a_fixed_origin_is_kept_for_an_absolute_clock_and_a_long_stretch_is_stepped():
    clock = SceneClock(1.7e9, origin_fixed=True, max_jump_s=1.0)
    assert clock.steps_to_clock(1.7e9 + 5.0, 0.0, H, 0).steps == pytest.approx(5000, abs=1)
    assert clock.origin_s == 1.7e9


def test_a_clock_far_ahead_is_a_jump_skipped_and_the_time_goes_on_from_it():
    clock = SceneClock(max_jump_s=1.0)
    clock.steps_to_clock(0.1, 0.0, H, 0)
    steps, skipped_s = clock.steps_to_clock(1.0e5, 0.1, H, 100)
    assert steps == 0 and skipped_s == pytest.approx(1.0e5 - 0.1, abs=1e-3)
    assert clock.origin_s == pytest.approx(1.0e5 - 0.1)
    assert clock.steps_to_clock(1.0e5 + 0.05, 0.1, H, 100) == ClockSteps(50)
    # a negative allowance makes every clock a jump, even one that brings no step
    assert SceneClock(max_jump_s=-1.0).steps_to_clock(0.0, 0.0, H, 0) == ClockSteps(0, 0.0)


def test_a_clock_while_holding_re_bases_so_the_held_time_is_not_caught_up():
    clock = SceneClock(max_jump_s=1.0)
    clock.hold_at(1.0, 0.2)
    assert clock.started and clock.origin_s == pytest.approx(0.8)
    assert clock.steps_to_clock(1.05, 0.2, H, 200) == ClockSteps(50)


def test_wall_clock_steps_are_those_of_the_wall_time_less_those_taken_and_given_up():
    clock = SceneClock()
    clock.start_wall(10.0, 0.0)
    assert clock.wall_steps_due(10.5, H, 0, 0) == 500
    assert clock.wall_steps_due(10.5, H, 300, 150) == 50


def test_the_steps_taken_early_are_those_due_and_the_next_within_one_step_so_the_lead_is_one_step_at_most():
    clock = SceneClock()
    clock.start_wall(10.0, 0.0)
    assert clock.steps_due_within(10.0, H, 0, 0) == 0  # before the first tick: its gap is not known yet
    clock.first_wall_tick(10.0, 0.0)
    assert clock.steps_due_within(10.0, H, 0, 0) == 1  # the first step is due within 1 ms
    assert clock.steps_due_within(10.0, H, 1, 0) == 0  # taken: the next waits for the wall clock
    assert clock.steps_due_within(10.0 + 0.4 * H, H, 0, 0) == 1
    assert clock.steps_due_within(10.0 + 0.4 * H, H, 1, 0) == 0
    assert clock.steps_due_within(10.0 + 1.2 * H, H, 1, 0) == 1  # due within a step of 1.2 ms: the second
    assert clock.steps_due_within(10.0 + 1.2 * H, H, 2, 0) == 0
    # Between the ticks of a 100 Hz publish rate: the steps since the last tick, and the next.
    assert clock.steps_due_within(10.0 + 4.3 * H, H, 0, 0) == 5
    assert clock.steps_due_within(10.0 + 4.3 * H, H, 3, 0) == 2
    assert clock.steps_due_within(10.5, H, 300, 150) == 51  # behind (a late tick): what was not given up
    assert clock.steps_due_within(10.5, H, 351, 150) == 0
    assert clock.steps_due_within(10.5, H, 360, 150) == 0  # never negative


def test_a_hold_on_the_wall_clock_is_a_gap_in_the_scene_time_not_steps_to_catch_up():
    clock = SceneClock(3.0)
    clock.start_wall(10.0, 0.25)  # resumed at engine time 0.25 s
    clock.skip_wall_gap(15.0, 0.25)  # held for 5 s
    assert clock.origin_s == pytest.approx(3.0 + 5.0)
    assert clock.wall_steps_due(15.0, H, 250, 0) == 0
    assert clock.wall_steps_due(15.5, H, 250, 0) == 500


def test_the_wall_time_before_the_first_tick_is_a_gap_and_only_that():
    clock = SceneClock(100.0)
    clock.start_wall(10.0, 0.0)  # the node is made
    clock.first_wall_tick(10.8, 0.0)  # its first tick, 0.8 s later (the rest of the graph was being built)
    assert clock.origin_s == pytest.approx(100.8)
    assert clock.wall_steps_due(10.8, H, 0, 0) == 0
    assert clock.wall_steps_due(10.8105, H, 0, 0) == 10
    clock.first_wall_tick(11.5, 0.01)  # later ticks change nothing
    assert clock.origin_s == pytest.approx(100.8)
    assert clock.wall_steps_due(11.5005, H, 10, 0) == 690


@pytest.mark.parametrize("steps, expected", [(1, [1]), (10, [10]), (19, [19]), (20, [20]), (25, [10, 15]),
                                             (100, [10] * 8 + [20])])
def test_a_tick_takes_its_steps_in_publish_periods_the_last_of_one_to_two(steps, expected):
    assert tick_chunks(steps, 10) == expected


def test_the_resume_hold_waits_until_it_ends_or_its_time_runs_out():
    hold = ResumeHold()
    assert not hold.active and not hold.waiting(0.0) and not hold.end()
    hold.start(100.0, 20.0)
    assert hold.active and hold.waiting(119.9) and not hold.waiting(120.0)
    assert hold.end() and not hold.active and not hold.end()
    hold.start(0.0, math.inf)
    assert hold.waiting(1e12)


def test_the_modules_import_neither_rclpy_nor_an_engine():
    assert modules_loaded_by(["virdas_ros.core.scene_clock", "virdas_ros.core.replay_queue",
                              "virdas_ros.core.geometric_goal"], ("pybullet", "rclpy")) == []


def test_after_an_answer_the_next_tick_comes_the_lead_before_a_period_after_the_input():
    phase = TickPhase(period_s=0.01, lead_s=0.002)
    assert phase.answered(1.000, 1.0012) == pytest.approx(0.0068)  # the answer's own steps took 1.2 ms
    assert phase.ticked()          # the brought-forward tick
    assert not phase.ticked()      # the next is a tick on the period again
    assert phase.answered(1.010, 1.0105) == pytest.approx(0.0075)  # a period later: brought forward again
    assert phase.answered(1.030, 1.039) is None  # an answer that ran past the lead: the ticks stay


def test_answers_faster_than_a_period_less_the_lead_leave_the_ticks_where_they_are():
    phase = TickPhase(period_s=0.01, lead_s=0.002)
    assert phase.answered(1.000, 1.0001) is not None
    assert phase.ticked()
    for k in range(1, 10):  # hand input at 1 kHz: a tick still comes every period
        assert phase.answered(1.000 + k * 0.001, 1.0001 + k * 0.001) is None
        assert not phase.early
    assert phase.answered(1.009 + 0.008, 1.0171) is not None  # input slows down again


@pytest.mark.parametrize("lead_s", [0.0, -0.001, 0.01, 0.02, math.nan])
def test_a_lead_outside_zero_to_the_period_turns_the_phase_off(lead_s):
    phase = TickPhase(period_s=0.01, lead_s=lead_s)
    assert phase.lead_s == 0.0
    assert phase.answered(1.0, 1.0) is None and phase.answered(2.0, 2.0) is None
    assert not phase.ticked()
