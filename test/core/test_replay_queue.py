"""The re-simulation's input queue: recorded inputs handed out in time order once the clock reaches them."""

import pytest

from virdas_ros.core.errors import InputError
from virdas_ros.core.replay_queue import DUE_TOLERANCE_S, ReplayQueue


def test_inputs_come_in_time_order_and_those_of_one_time_in_their_recorded_order():
    queue = ReplayQueue([(0.2, "spring b"), (0.1, "wrench"), (0.2, "spring c"), (0.3, "joints")])
    assert len(queue) == 4 and queue.first_time_s == pytest.approx(0.1)
    assert queue.pop_due(0.05) == []
    assert queue.pop_due(0.2) == ["wrench", "spring b", "spring c"]
    assert len(queue) == 1 and queue.first_time_s == pytest.approx(0.3)
    assert queue.pop_due(0.2) == []
    assert queue.pop_due(10.0) == ["joints"] and not queue


def test_an_input_a_rounding_error_after_the_clock_is_due_one_further_waits():
    queue = ReplayQueue([(0.003, "on the grid"), (0.003 + 10 * DUE_TOLERANCE_S, "later")])
    assert queue.pop_due(0.003 - 0.5 * DUE_TOLERANCE_S) == ["on the grid"]
    assert queue.pop_due(0.003) == []


def test_an_empty_queue_has_no_first_time():
    queue: ReplayQueue[str] = ReplayQueue(())
    assert len(queue) == 0 and queue.pop_due(1.0) == []
    with pytest.raises(InputError, match="no recorded inputs"):
        _ = queue.first_time_s
