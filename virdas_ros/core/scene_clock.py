"""The physics' time: scene time of its engine's time, the steps a clock or the wall clock asks for,
and the hold of a resumed simulation (no rclpy; docs/simulated-time.md, docs/reliability.md).

Scene time [s] is ``origin_s`` plus the engine's time: the stamps of everything the physics
publishes. On simulated time (lockstep) each /clock asks for the steps up to it, on a grid of whole
steps from the origin so that a re-simulation lands on the same stamps however the clock messages
happen to arrive; on the wall clock each tick asks for the steps the wall time since the start holds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

ABSOLUTE_CLOCK_S = 1.0e6
"""Clock values above this [s] (about 11.6 days) are wall-clock times, not a simulated clock."""

GRID_TOLERANCE_STEPS = 1.0e-6
"""A clock this little short of a grid step [steps] reaches it: a clock on the grid must not lose a step to rounding."""


def tick_chunks(steps: int, steps_per_publish: int) -> list[int]:
    """The runs a wall-clock tick takes its ``steps`` in, the states published after each: whole publish
    periods, the last of one to two (so that a tick on time, a step more or less than a period, publishes
    once). A late tick that catches up many steps so still publishes every period of simulated time:
    one state per tick fell to a few a second on a starved machine, and the stiffness controller then
    took the physics for silent."""
    chunks = []
    while steps > 2 * steps_per_publish:
        chunks.append(steps_per_publish)
        steps -= steps_per_publish
    chunks.append(steps)
    return chunks


class ClockSteps(NamedTuple):
    """What a /clock asks of the engine: ``steps`` to take (may be <= 0: none), or, for a clock more than the
    allowed jump ahead, none and the ``skipped_s`` [s] of its jump (the origin is then re-based to it; None: no jump)."""

    steps: int
    skipped_s: float | None = None


class SceneClock:
    """Scene time [s] = ``origin_s`` + engine time [s].

    ``origin_fixed``: the origin is given (a re-simulation's first recorded input) and no clock
    re-bases it. ``max_jump_s``: a clock further ahead of the simulation than this is a jump, not
    stepped. ``wall_start_s``: the monotonic wall time [s] of engine time 0 (wall-clock mode).
    """

    def __init__(self, origin_s: float = 0.0, *, origin_fixed: bool = False, max_jump_s: float = math.inf) -> None:
        self.origin_s = float(origin_s)
        self.origin_fixed = origin_fixed
        self.max_jump_s = max_jump_s
        self.started = False  # a clock has come (lockstep)
        self.wall_start_s = 0.0
        self.wall_ticked = False

    def scene_time_s(self, engine_time_s: float) -> float:
        return self.origin_s + engine_time_s

    def rebase(self, scene_time_s: float, engine_time_s: float) -> None:
        """Make ``engine_time_s`` scene time ``scene_time_s`` from now on."""
        self.origin_s = scene_time_s - engine_time_s

    # --- simulated time (lockstep) ---------------------------------------------------------
    def steps_to_clock(self, clock_s: float, engine_time_s: float, timestep_s: float, steps_done: int) -> ClockSteps:
        """The steps of ``timestep_s`` that reach the clock ``clock_s`` [s] after ``steps_done`` steps.

        The first clock starts the time: a simulated clock that starts near zero is taken as it is;
        an absolute one (a recording's wall-clock time) is re-based so that the engine's time now is
        its first tick. A clock more than ``max_jump_s`` ahead (a corrupt clock: stepping the whole
        gap would block for as long as it takes) re-bases the origin to it: the gap is skipped.
        """
        if not self.started:
            self.started = True
            if not self.origin_fixed and clock_s > ABSOLUTE_CLOCK_S:
                self.rebase(clock_s, engine_time_s)
        due = int(math.floor((clock_s - self.origin_s) / timestep_s + GRID_TOLERANCE_STEPS)) - steps_done
        if due * timestep_s > self.max_jump_s and not self.origin_fixed:
            self.rebase(clock_s, engine_time_s)
            return ClockSteps(0, due * timestep_s)
        return ClockSteps(due)

    def hold_at(self, clock_s: float, engine_time_s: float) -> None:
        """A clock while the simulation holds: re-based to it, so that the held clock time is not caught up."""
        self.started = True
        self.rebase(clock_s, engine_time_s)

    # --- wall clock --------------------------------------------------------------------------
    def start_wall(self, wall_s: float, engine_time_s: float) -> None:
        """Run on the wall clock from ``wall_s`` [s, monotonic] with the engine at ``engine_time_s``."""
        self.wall_start_s = wall_s - engine_time_s

    def first_wall_tick(self, wall_s: float, engine_time_s: float) -> None:
        """At the first tick on the wall clock, the wall time since ``start_wall`` (a graph building its other
        nodes, an executor not spinning yet) is a gap in the scene time, not simulated time to catch up:
        caught up, it came as one tick's backlog, given up with a report that the physics falls behind."""
        if not self.wall_ticked:
            self.wall_ticked = True
            self.skip_wall_gap(wall_s, engine_time_s)

    def wall_steps_due(self, wall_s: float, timestep_s: float, steps_done: int, steps_behind: int) -> int:
        """The steps the wall time ``wall_s`` asks for, less those taken and those given up (``steps_behind``)."""
        return int((wall_s - self.wall_start_s) / timestep_s) - steps_done - steps_behind

    def steps_due_within(self, wall_s: float, timestep_s: float, steps_done: int, steps_behind: int) -> int:
        """The steps due at ``wall_s`` and the next one if it is due within a step (0 before the first tick):
        taken now, the simulation leads the wall clock by one step at most."""
        # (a millionth of a step more: 10.0 + 1e-3 - 10.0 is a hair under 1e-3 in floats)
        ahead_s = timestep_s * (1.0 + 1e-6)
        return max(0, self.wall_steps_due(wall_s + ahead_s, timestep_s, steps_done, steps_behind)) if self.wall_ticked else 0

    def skip_wall_gap(self, wall_s: float, engine_time_s: float) -> None:
        """Go on at ``wall_s`` from where the engine stands: the wall time since it stopped stepping (a hold)
        is a gap in the scene time, not simulated time to catch up."""
        self.origin_s += wall_s - self.wall_start_s - engine_time_s
        self.wall_start_s = wall_s - engine_time_s


class TickPhase:
    """Where the wall-clock ticks fall against the hand's input.

    A hand pose arrives at its own phase against the physics' ticks: with both at the publish rate, the
    answer to a pose (its steps and state, ``PhysicsNode.step_for_new_spring``) found anything from none
    to a whole period of steps still to take, and took them before its state could leave. After an answer
    the next tick is brought forward to ``lead_s`` before a period has passed: it takes the steps up to
    shortly before the next pose is due and publishes no state of its own unless one is owed, so that the
    next answer finds only the last ``lead_s`` of steps to take, and one state leaves a period instead of two.

    Hand input faster than that (answers less than a period less ``lead_s`` apart) leaves the ticks where they
    are: the answers keep the simulation up to date, and a tick still comes every period for the contacts,
    markers and clock. ``lead_s`` outside (0, ``period_s``) turns it off.
    """

    def __init__(self, period_s: float, lead_s: float) -> None:
        self.period_s = float(period_s)
        self.lead_s = float(lead_s) if 0.0 < lead_s < period_s else 0.0
        self.early = False  # the next tick was brought forward
        self._last_answer_s = -math.inf

    def answered(self, started_s: float, now_s: float) -> float | None:
        """A state answered new hand input: the answer began at ``started_s`` (the input had come) and ended at
        ``now_s`` [s, monotonic]. The time [s] from now to re-arm the tick timer with (the next tick then comes
        ``lead_s`` before a period after the input), or None to leave the ticks where they are."""
        sparse = started_s - self._last_answer_s >= self.period_s - self.lead_s
        self._last_answer_s = started_s
        delay_s = started_s + self.period_s - self.lead_s - now_s
        if not self.lead_s or not sparse or delay_s <= 0.0:  # (an answer longer than that: a starved machine)
            return None
        self.early = True
        return delay_s

    def ticked(self) -> bool:
        """At a tick: whether it is a brought-forward one (the timer then goes back to ``period_s`` from now)."""
        early, self.early = self.early, False
        return early


class ResumeHold:
    """A resumed simulation stands still until the hand's input is back, or for ``wait_s`` [s] of wall time at most.

    A physics process killed and restarted mid-session resumes from its checkpoint (docs/reliability.md).
    Until discovery has matched it with the stiffness controller (up to 8 s after a SIGKILL on a loaded
    machine, even when the controller's publisher is already in the graph) a held part would fall out
    of the hand; without any hand input it goes on after the wait.
    """

    def __init__(self) -> None:
        self.until_wall_s = -math.inf

    @property
    def active(self) -> bool:
        return self.until_wall_s != -math.inf

    def start(self, wall_s: float, wait_s: float) -> None:
        self.until_wall_s = wall_s + wait_s

    def waiting(self, wall_s: float) -> bool:
        """True while the hold is on and its wait has not run out at ``wall_s`` [s] (False without a hold)."""
        return wall_s < self.until_wall_s

    def end(self) -> bool:
        """End the hold; False if there was none."""
        if not self.active:
            return False
        self.until_wall_s = -math.inf
        return True
