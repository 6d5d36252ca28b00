"""PaceMonitor: one report when a loop falls behind real time (with the factor reached), one when it keeps up again."""

import pytest

from virdas_ros.core.pace import PaceMonitor


def run(monitor, ticks):
    """Feed (wall [s], simulated [s], dropped) ticks; the reports, with the wall time of each."""
    return [(wall, report) for wall, simulated, dropped in ticks
            if (report := monitor.update(wall, simulated, dropped)) is not None]


def test_a_loop_that_keeps_up_is_never_reported():
    assert run(PaceMonitor(), [(0.01 * k, 0.01 * k, False) for k in range(1000)]) == []


def test_falling_behind_is_reported_once_with_the_factor_over_the_measuring_time_then_the_recovery_once():
    monitor = PaceMonitor(measure_s=2.0, recover_s=5.0)
    slow = [(10.0 + 0.01 * k, 10.0 + 0.006 * k, True) for k in range(1000)]     # 10 s at 0.6x
    wall_end, simulated_end = slow[-1][0], slow[-1][1]
    fast = [(wall_end + 0.01 * k, simulated_end + 0.01 * k, False) for k in range(1, 1000)]  # real time again
    reports = run(monitor, [(0.01 * k, 0.01 * k, False) for k in range(1000)] + slow + fast)
    assert len(reports) == 2
    (wall_behind, behind), (wall_back, back) = reports
    assert behind.behind and behind.real_time_factor == pytest.approx(0.6, abs=1e-6)
    assert wall_behind == pytest.approx(12.0, abs=0.011) and behind.window_s == pytest.approx(2.0, abs=0.011)
    assert not back.behind and wall_back == pytest.approx(wall_end + 5.0, abs=0.011)
    assert back.window_s == pytest.approx(wall_end - 10.0)
    assert monitor.worst_real_time_factor == pytest.approx(0.6, abs=1e-6) and not monitor.in_slow_spell


def test_a_spell_shorter_than_the_measuring_time_is_not_reported_and_a_later_one_is():
    monitor = PaceMonitor(measure_s=2.0, recover_s=1.0)
    blip = [(0.01 * k, 0.005 * k, True) for k in range(50)]                       # 0.5 s behind
    calm = [(0.5 + 0.01 * k, 0.25 + 0.01 * k, False) for k in range(1, 200)]      # 2 s on time
    later = [(2.5 + 0.01 * k, 2.23 + 0.008 * k, True) for k in range(400)]         # behind again at 0.8x
    reports = run(monitor, blip + calm + later)
    assert len(reports) == 1 and reports[0][1].behind
    assert reports[0][1].real_time_factor == pytest.approx(0.8, abs=1e-6)


def test_one_late_tick_whose_steps_past_the_catch_up_are_given_up_is_not_a_slow_spell():
    monitor = PaceMonitor(measure_s=2.0, recover_s=5.0)
    on_time = [(0.01 * k, 0.01 * k, False) for k in range(1, 100)]
    late = [(1.5, 0.99, True)]  # 0.5 s late: 0.1 s caught up in this tick, the rest given up
    after = [(1.5 + 0.01 * k, 1.09 + 0.01 * k, False) for k in range(1, 800)]
    assert run(monitor, on_time + late + after) == [] and not monitor.in_slow_spell
    assert monitor.worst_real_time_factor is None
