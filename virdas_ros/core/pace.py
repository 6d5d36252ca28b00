"""Whether a wall-clock loop keeps real time: the real-time factor it reaches, reported once per slow spell (no rclpy)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PaceReport:
    """``behind``: the loop fell behind and reaches ``real_time_factor`` (simulated over wall time
    [s/s]) over ``window_s``; else it keeps real time again, after a slow spell of ``window_s``."""

    behind: bool
    real_time_factor: float
    window_s: float

    def text(self, steps_behind: int) -> str:
        """The line that tells it, with the steps the loop is behind so far."""
        if self.behind:
            return (f"physics cannot keep real time: it reaches {self.real_time_factor:.2f} of real time over "
                    f"{self.window_s:.1f} s ({steps_behind} steps behind so far; the simulation runs slower "
                    "than the wall clock)")
        return f"physics keeps real time again after a slow spell of {self.window_s:.1f} s ({steps_behind} steps behind in all)"


class PaceMonitor:
    """Tells once when a loop stepping simulated time on the wall clock falls behind, and once when it keeps up again.

    ``update`` is called every tick with the wall time, the simulated time and whether this tick
    had to drop steps (it could not catch up). The first dropped step opens a slow spell; after
    ``measure_s`` of wall time in it, one report gives the real-time factor reached over that time.
    A spell ends after ``recover_s`` without a dropped step (one report), and a later fall behind is
    told again. Between reports, nothing: a per-tick log line would itself cost the loop time. A spell
    whose factor over the measuring time is at least ``keeps_up_factor`` is no slow spell (a tick that
    came late once, the steps past its catch-up given up, and real time kept since): it ends unreported.
    """

    def __init__(self, measure_s: float = 2.0, recover_s: float = 5.0, keeps_up_factor: float = 0.99) -> None:
        self.measure_s = measure_s
        self.recover_s = recover_s
        self.keeps_up_factor = keeps_up_factor
        self._spell_start: tuple[float, float] | None = None  # (wall [s], simulated [s]) at the first dropped step
        self._reported = False
        self._last_behind_wall_s = 0.0
        self.worst_real_time_factor: float | None = None  # the lowest factor reported so far

    @property
    def in_slow_spell(self) -> bool:
        return self._spell_start is not None

    def update(self, wall_s: float, simulated_s: float, dropped_steps: bool) -> PaceReport | None:
        if dropped_steps:
            self._last_behind_wall_s = wall_s
            if self._spell_start is None:
                self._spell_start, self._reported = (wall_s, simulated_s), False
        if self._spell_start is None:
            return None
        start_wall_s, start_simulated_s = self._spell_start
        elapsed_s = wall_s - start_wall_s
        if not self._reported and elapsed_s >= self.measure_s:
            factor = (simulated_s - start_simulated_s) / elapsed_s
            if factor >= self.keeps_up_factor:
                self._spell_start = None
                return None
            self._reported = True
            if self.worst_real_time_factor is None or factor < self.worst_real_time_factor:
                self.worst_real_time_factor = factor
            return PaceReport(True, factor, elapsed_s)
        if wall_s - self._last_behind_wall_s >= self.recover_s:
            self._spell_start = None
            if self._reported:  # a spell too short to be measured ends unreported, as it began
                return PaceReport(False, 1.0, self._last_behind_wall_s - start_wall_s)
        return None
