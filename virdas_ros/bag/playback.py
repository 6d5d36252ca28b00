"""Playback timing without ROS: bag time to wall time at a rate, with pause and resume, the /clock ticks of a
real-time playback, and remap rules."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from virdas_ros.core.errors import InputError


def parse_remaps(rules: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``old:=new`` rules as a mapping of absolute topic names."""
    mapping: dict[str, str] = {}
    for rule in rules:
        old, separator, new = rule.partition(":=")
        if not separator or not old.strip() or not new.strip():
            raise InputError(f"remap rule {rule!r} must have the form old_topic:=new_topic")
        old, new = old.strip(), new.strip()
        mapping[old if old.startswith("/") else "/" + old] = new if new.startswith("/") else "/" + new
    return mapping


class PlaybackClock:
    """Bag time [ns] as a function of wall time: ``bag = anchor_bag + rate * (wall - anchor_wall)``.

    While paused the bag time stands still; resuming re-anchors, so a pause shifts every
    later message by its length and nothing is skipped. ``wall_ns`` is injectable so that
    tests can drive the clock.
    """

    def __init__(self, rate: float, bag_start_ns: int, *, paused: bool = False,
                 wall_ns: Callable[[], int] = time.monotonic_ns) -> None:
        if not (rate > 0.0 and rate < float("inf")):
            raise InputError(f"playback rate must be finite and > 0, got {rate!r}")
        self.rate = float(rate)
        self._wall_ns = wall_ns
        self._lock = threading.Lock()
        self.changed = threading.Event()  # set on pause, resume, reset, so sleepers re-plan
        self.reset(bag_start_ns, paused=paused)

    def reset(self, bag_start_ns: int, *, paused: bool | None = None) -> None:
        with self._lock:
            self._anchor_bag_ns = int(bag_start_ns)
            self._anchor_wall_ns = self._wall_ns()
            if paused is not None:
                self._paused = paused
        self.changed.set()

    @property
    def paused(self) -> bool:
        return self._paused

    def now_ns(self) -> int:
        """The current bag time [ns]."""
        with self._lock:
            if self._paused:
                return self._anchor_bag_ns
            return self._anchor_bag_ns + int(self.rate * (self._wall_ns() - self._anchor_wall_ns))

    def wall_until_ns(self, bag_time_ns: int) -> int | None:
        """Wall time [ns] left until ``bag_time_ns`` is due (<= 0: due now), None while paused."""
        with self._lock:
            if self._paused:
                return None
            due_wall_ns = self._anchor_wall_ns + (bag_time_ns - self._anchor_bag_ns) / self.rate
            return int(due_wall_ns - self._wall_ns())

    def pause(self) -> bool:
        """Pause; returns False if already paused."""
        with self._lock:
            if self._paused:
                return False
            self._anchor_bag_ns += int(self.rate * (self._wall_ns() - self._anchor_wall_ns))
            self._anchor_wall_ns = self._wall_ns()
            self._paused = True
        self.changed.set()
        return True

    def resume(self) -> bool:
        """Resume; returns False if not paused."""
        with self._lock:
            if not self._paused:
                return False
            self._anchor_wall_ns = self._wall_ns()
            self._paused = False
        self.changed.set()
        return True

    def toggle(self) -> bool:
        """Pause if running, resume if paused; returns the new paused state."""
        if self.paused:
            self.resume()
        else:
            self.pause()
        return self.paused


class ClockTicker:
    """When a real-time playback publishes /clock: every ``period_ns`` of wall time [ns, monotonic] from
    ``start_wall_ns``; after a stall it goes on a period from then, without a burst of the ticks it missed."""

    def __init__(self, period_ns: int, start_wall_ns: int) -> None:
        self.period_ns = period_ns
        self.next_wall_ns = start_wall_ns

    def until_ns(self, wall_ns: int) -> int:
        """Wall time [ns] until the next tick is due (<= 0: due now)."""
        return self.next_wall_ns - wall_ns

    def ticked(self, wall_ns: int) -> None:
        """A tick was published at ``wall_ns``: plan the next."""
        self.next_wall_ns += self.period_ns
        if self.next_wall_ns < wall_ns:
            self.next_wall_ns = wall_ns + self.period_ns
