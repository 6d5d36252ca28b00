"""The hand-part loop around the stiffness controller: hand-pose stamps, the loop-delay estimate, the glove's grasp intent.

Pure bookkeeping on times in seconds or nanoseconds of the node's clock (simulated time on a
lockstep replay), so that the stiffness controller node only converts messages and publishes.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

from virdas_ros.core.errors import InputError
from virdas_ros.core.stiffness import StiffnessState


@dataclass
class HandStampGate:
    """The time base of the hand poses while a part is held.

    The spring's time is the hand poses' stamps, so a stamp that goes back, or leaps ahead of
    the previous valid pose's by more than ``max_stamp_jump_s`` beyond the time that passed on
    the node's clock, is rejected. Only valid poses count as heard: one far-future stamp must
    not make every later pose "not after the previous time" while the tracker timeout, fed by
    those rejected poses, never fires. After ``tracker_timeout_s`` without a valid pose any stamp
    starts a new time base (a tracker restarted with another clock, a recording looped). The
    stamps are checked only while a spring runs, since only a grasp uses the spring's time.
    """

    tracker_timeout_s: float
    max_stamp_jump_s: float
    stamp_s: float = -math.inf
    """Stamp of the newest valid hand pose [s]."""
    received_ns: int | None = None
    """Node clock when the newest valid hand pose arrived [ns]; None before the first."""

    def check(self, stamp_s: float, now_ns: int, spring_running: bool) -> bool:
        """True if ``stamp_s`` starts a new time base; InputError for one that goes back or leaps ahead."""
        if self.received_ns is None or not spring_running:
            return False
        elapsed_s = self.silent_for_s(now_ns)
        backwards = stamp_s <= self.stamp_s
        leaping = stamp_s - self.stamp_s - max(elapsed_s, 0.0) > self.max_stamp_jump_s
        if elapsed_s > self.tracker_timeout_s:
            return backwards or leaping
        if backwards:
            raise InputError(f"stamp {stamp_s:.6f} s is not after the previous time {self.stamp_s:.6f} s")
        if leaping:
            raise InputError(f"stamp {stamp_s:.6f} s leaps {stamp_s - self.stamp_s:.3f} s ahead of the "
                             f"previous pose, {elapsed_s:.3f} s after it (more than max_stamp_jump_s "
                             f"{self.max_stamp_jump_s:g} s beyond)")
        return False

    def accept(self, stamp_s: float, now_ns: int) -> None:
        """Record a valid hand pose stamped ``stamp_s`` that arrived at ``now_ns``."""
        self.stamp_s, self.received_ns = stamp_s, now_ns

    def silent_for_s(self, now_ns: int) -> float:
        """Time since the newest valid hand pose [s]; since the clock's zero before the first."""
        return (now_ns - (self.received_ns or 0)) * 1e-9

    def heard_within_timeout(self, now_ns: int) -> bool:
        """Whether a valid hand pose came within ``tracker_timeout_s``."""
        return self.received_ns is not None and self.silent_for_s(now_ns) <= self.tracker_timeout_s


@dataclass
class LoopDelayEstimate:
    """The loop's transport delay, measured: the age of the part state in hand plus the part
    states' interval, never less than ``floor_s`` (the nominal delay), the largest of the last
    ``window_s`` of estimates, so that one fast update does not loosen the stability clamp.

    While the part states are older than ``part_state_timeout_s`` the physics is silent (killed,
    restarting, cut off), not slow: the estimate from when the last state came is held, and the
    ages seen during the outage are dropped. Fed the outage's age, the clamp would soften a held
    part's spring towards nothing while the physics restarts, and the resumed physics would drop
    the part.
    """

    floor_s: float
    part_state_timeout_s: float
    slow_warning_s: float
    window_s: float = 1.0
    interval_s: float = 0.01
    """Smoothed interval between part-state messages [s]."""
    received_s: float | None = None
    """Node clock when the newest part states came [s]; None before the first."""
    silent: bool = False
    too_slow: bool = False
    """The measured delay is above ``slow_warning_s`` and the clamp is softening the held part's spring."""
    _at_last_state_s: float = field(init=False)
    # (time, estimate) pairs with decreasing estimates: the window's maximum in amortized O(1)
    _estimates: deque[tuple[float, float]] = field(default_factory=deque, init=False)

    def __post_init__(self) -> None:
        self._at_last_state_s = self.floor_s

    def part_states_came(self, now_s: float) -> bool:
        """Record part states at ``now_s``; True if they end a silence."""
        if self.received_s is not None:
            interval_s = now_s - self.received_s
            if interval_s <= self.part_state_timeout_s:  # an outage is not the states' rate
                self.interval_s = 0.9 * self.interval_s + 0.1 * interval_s
        self.received_s = now_s
        self._at_last_state_s = self._estimates[0][1] if self._estimates else self.floor_s
        resumed, self.silent = self.silent, False
        return resumed

    def age_s(self, now_s: float) -> float:
        """How long ago the newest part states came [s]; 0 before the first."""
        return 0.0 if self.received_s is None else now_s - self.received_s

    def check_silent(self, now_s: float) -> bool:
        """Whether the physics is silent now; True only at the update that finds a silence begun."""
        if self.age_s(now_s) > self.part_state_timeout_s and not self.silent:
            self.silent = True
            return True
        return False

    def estimate_s(self, now_s: float) -> float:
        """The delay to clamp for now [s]."""
        age_s = self.age_s(now_s)
        if age_s > self.part_state_timeout_s and self.received_s is not None:  # (an age needs a state)
            self._estimates = deque([(self.received_s, self._at_last_state_s)])
            return self._at_last_state_s
        estimate_s = max(self.floor_s, age_s + self.interval_s)
        while self._estimates and self._estimates[-1][1] <= estimate_s:
            self._estimates.pop()
        self._estimates.append((now_s, estimate_s))
        while self._estimates[0][0] < now_s - self.window_s:
            self._estimates.popleft()
        return self._estimates[0][1]

    def slow_loop_report(self, part_name: str, delay_s: float, state: StiffnessState, now_s: float) -> LoopReport | None:
        """A report when the delay ``delay_s`` [s] starts making the clamp soften the held part's spring, and
        when that ends; None otherwise. A spring clamped for a slow loop is stable but soft, and with its
        weight carried a part then floats almost free (docs/reliability.md)."""
        slow = delay_s > self.slow_warning_s and state.force.clamp_active
        was_slow, self.too_slow = self.too_slow, slow
        stiffness = state.force.stiffness_used
        if slow and not was_slow:
            return LoopReport(True, (
                f"the hand-part loop takes {1e3 * delay_s:.0f} ms (> {1e3 * self.slow_warning_s:.0f} ms; the newest part "
                f"state is {1e3 * self.age_s(now_s):.0f} ms old): the stability clamp holds {part_name!r} at "
                f"{stiffness:.3g} N/m, too soft to place it; give the physics a core of its own or a lower rate_hz"))
        if was_slow and not slow:
            return LoopReport(False, f"the hand-part loop is back to {1e3 * delay_s:.0f} ms: {part_name!r} at "
                                     f"{stiffness:.3g} N/m")
        return None


@dataclass(frozen=True)
class LoopReport:
    """A change of the loop's speed worth a log line: ``slow`` (a warning) or back to normal (info)."""

    slow: bool
    text: str


@dataclass
class GraspIntent:
    """What the glove asks for: closed or open, and whether a grasp waits to be made.

    A grasp waits (``pending``) while the glove is closed and no part is held: at the glove's
    closing until a part is taken, and again after a release the glove did not ask for (the
    tracker went silent, its stamps started a new time base), so that the part is taken again
    as soon as the hand is heard.
    """

    glove_closed: bool = False
    pending: bool = False

    def glove(self, closed: bool) -> Literal["grasp", "release"] | None:
        """A glove sample: "grasp" when it closes, "release" when it opens, None when unchanged."""
        change: Literal["grasp", "release"] | None = None
        if closed and not self.glove_closed:
            self.pending, change = True, "grasp"
        elif not closed and self.glove_closed:
            self.pending, change = False, "release"
        self.glove_closed = closed
        return change

    def rearm(self) -> None:
        """After a release the glove did not ask for: grasp again while it stays closed."""
        self.pending = self.glove_closed
