"""Time conversions between builtin_interfaces/Time and seconds or nanoseconds."""

from builtin_interfaces.msg import Time

from virdas_ros.ros.conversions import seconds_to_time, time_to_ns, time_to_seconds


def test_nanoseconds_of_a_stamp_are_exact_where_seconds_as_a_float_are_not() -> None:
    stamp = Time(sec=1_797_852_197, nanosec=700_676_673)  # a wall-clock stamp of 2026
    assert time_to_ns(stamp) == 1_797_852_197_700_676_673
    assert int(time_to_seconds(stamp) * 1e9) != time_to_ns(stamp)  # a double keeps about 0.2 us of it


def test_seconds_to_time_rounds_to_the_nanosecond_and_carries_into_the_seconds() -> None:
    assert time_to_ns(seconds_to_time(2.0 - 1e-10)) == 2_000_000_000
    assert time_to_ns(seconds_to_time(0.25)) == 250_000_000
