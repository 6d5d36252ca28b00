"""The inputs of a re-simulation: recorded inputs handed out once the clock reaches their time (no rclpy).

A re-simulation feeds a recorded session's inputs (hand wrenches, springs, joint specs) to the
physics, each at its recorded time on the recorded clock, so that every run steps through the same
inputs. Times are scene times [s]; inputs of the same time keep their recorded order.
"""

from __future__ import annotations

import collections
from collections.abc import Iterable
from typing import Generic, TypeVar

from virdas_ros.core.errors import InputError

T = TypeVar("T")

DUE_TOLERANCE_S = 1.0e-9
"""An input this little [s] after the clock is due: a recorded time on the step grid must not wait a step for rounding."""


class ReplayQueue(Generic[T]):
    """Recorded ``(time [s], input)`` pairs, in time order, handed out by :meth:`pop_due`."""

    def __init__(self, inputs: Iterable[tuple[float, T]]) -> None:
        self._queue = collections.deque(sorted(inputs, key=lambda item: item[0]))  # stable: ties keep their order

    def __len__(self) -> int:
        return len(self._queue)

    @property
    def first_time_s(self) -> float:
        """The time [s] of the first input (the re-simulation's engine time 0); InputError if there is none."""
        if not self._queue:
            raise InputError("no recorded inputs to re-simulate")
        return self._queue[0][0]

    def pop_due(self, now_s: float) -> list[T]:
        """The inputs whose time has come at ``now_s`` [s], in order, taken off the queue."""
        queue, due_s = self._queue, now_s + DUE_TOLERANCE_S
        due: list[T] = []
        while queue and queue[0][0] <= due_s:
            due.append(queue.popleft()[1])
        return due
