"""Playback timing with a driven wall clock: rate, pause, resume, the /clock ticks, remap rules."""

import pytest

from virdas_ros.bag.playback import ClockTicker, PlaybackClock, parse_remaps
from virdas_ros.core.errors import InputError


class FakeWall:
    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


def test_rate_scales_bag_time() -> None:
    wall = FakeWall()
    clock = PlaybackClock(2.0, 1_000, wall_ns=wall)
    wall.now_ns = 500
    assert clock.now_ns() == 2_000
    assert clock.wall_until_ns(3_000) == 500


def test_pause_freezes_bag_time_and_resume_shifts_the_rest() -> None:
    wall = FakeWall()
    clock = PlaybackClock(1.0, 0, wall_ns=wall)
    wall.now_ns = 100
    assert clock.pause() and not clock.pause()
    assert clock.wall_until_ns(150) is None
    wall.now_ns = 10_000
    assert clock.now_ns() == 100
    assert clock.resume() and not clock.resume()
    assert clock.wall_until_ns(150) == 50
    assert clock.toggle() is True and clock.toggle() is False


def test_start_paused() -> None:
    clock = PlaybackClock(1.0, 5, paused=True, wall_ns=FakeWall())
    assert clock.paused and clock.now_ns() == 5


@pytest.mark.parametrize("rate", [0.0, -1.0, float("inf"), float("nan")])
def test_bad_rate(rate) -> None:
    with pytest.raises(InputError, match="playback rate must be finite and > 0"):
        PlaybackClock(rate, 0)


def test_remap_rules() -> None:
    assert parse_remaps(["/hand/pose:=/replay/hand", "glove/grasp:=g"]) == {
        "/hand/pose": "/replay/hand", "/glove/grasp": "/g"}
    with pytest.raises(InputError, match="must have the form old_topic:=new_topic"):
        parse_remaps(["/hand/pose=/x"])


def test_clock_ticks_come_every_period_and_after_a_stall_go_on_from_then_without_a_burst():
    ticker = ClockTicker(10_000_000, 1_000)
    assert ticker.until_ns(1_000) == 0  # the first tick is due at the start
    ticker.ticked(1_000)
    assert ticker.until_ns(4_000_000) == 10_001_000 - 4_000_000
    ticker.ticked(10_001_500)  # on time (a little late): the grid holds
    assert ticker.next_wall_ns == 20_001_000
    ticker.ticked(95_000_000)  # a stall of several periods: the next a period from now, not the missed ones
    assert ticker.next_wall_ns == 105_000_000 and ticker.until_ns(95_000_000) == 10_000_000
