"""The counting and summary helpers of bench/soak.py (pure, no ROS, no timing)."""

import math

import numpy as np
import pytest


def test_slope_is_per_minute_and_nan_without_two_distinct_times(soak):
    t = np.arange(0.0, 120.0, 1.0)
    assert soak.slope_per_min(t, 3.0 + 0.5 * t) == pytest.approx(30.0)
    assert math.isnan(soak.slope_per_min([1.0], [2.0]))
    assert math.isnan(soak.slope_per_min([1.0, 1.0], [2.0, 3.0]))


def test_rss_summary_fits_the_second_half_only(soak):
    t = np.arange(0.0, 101.0)
    rss = np.where(t < 50, 100e6 + t * 1e6, 150e6)  # grows for 50 s, then flat
    summary = soak.rss_summary(t, rss)
    assert summary["start_mb"] == pytest.approx(100.0)
    assert summary["end_mb"] == pytest.approx(150.0)
    assert summary["max_mb"] == pytest.approx(150.0)
    assert summary["slope_mb_per_min"] == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(soak.rss_summary([], [])["end_mb"])


def test_cpu_summary_mean_and_p95(soak):
    summary = soak.cpu_summary(np.arange(1, 101))
    assert summary["mean_percent"] == pytest.approx(50.5)
    assert summary["p95_percent"] == pytest.approx(95.05)
    assert summary["max_percent"] == 100
    assert math.isnan(soak.cpu_summary([])["mean_percent"])


def test_node_key_reads_every_way_a_message_names_its_node(soak):
    assert soak.node_key("/physics") == soak.node_key("physics") == soak.node_key("physics.child") == "physics"


def test_account_counts_from_the_first_recorded_sequence(soak):
    # Published 10; the recorder's subscription matched after 3 of them; it has 4..10.
    row = soak.account(10, [4, 5, 6, 7, 8, 9, 10])
    assert (row["before_subscription"], row["recorded"], row["gaps"], row["tail"], row["lost"]) == (3, 7, 0, 0, 0)


def test_account_finds_gaps_tail_duplicates_and_uncounted_publications(soak):
    row = soak.account(12, [2, 3, 5, 5, 6, 9])  # 4, 7, 8 missing; 10..12 never arrived; 5 twice
    assert row["before_subscription"] == 1
    assert (row["recorded"], row["duplicates"], row["gaps"], row["tail"]) == (5, 1, 3, 3)
    assert row["lost"] == 12 - 1 - 5 == row["gaps"] + row["tail"]
    assert soak.account(3, [1, 2, 3, 4])["beyond_count"] == 1  # the counter missed one: flagged
    assert soak.account(None, [7, 8, 10])["lost"] == 1  # /rosout: not counted, only its gaps


def test_account_of_a_publisher_with_nothing_recorded(soak):
    # Its only messages went out while its node was built: before subscription, not lost.
    assert soak.account(5, [], published_when_built=5)["lost"] == 0
    # Messages after that were never recorded: lost.
    row = soak.account(8, [], published_when_built=5)
    assert (row["before_subscription"], row["lost"]) == (5, 3)
    # All of it before the recorder subscribed to the topic: not lost.
    assert soak.account(8, [], published_when_built=0, subscribed_ns=100, last_publish_ns=99)["lost"] == 0
    assert soak.account(8, [], published_when_built=0, subscribed_ns=100, last_publish_ns=101)["lost"] == 8
    assert soak.account(0, [])["lost"] == 0


def test_subscribed_times_are_read_from_the_recorder_log(soak):
    log = ("[INFO] [1765000000.123456789] [session_recorder]: subscribed to /hand/pose [geometry_msgs/msg/PoseStamped]\n"
           "[WARN] [1765000001.000000000] [session_recorder]: something else\n"
           "[INFO] [1765000002.5] [session_recorder]: subscribed to /rosout [rcl_interfaces/msg/Log]\n")
    assert soak.subscribed_times_ns(log) == {"/hand/pose": 1765000000123456789, "/rosout": 1765000002500000000}


def test_backlog_max_is_the_most_published_and_not_yet_received(soak):
    publish = [0, 1, 2, 3, 4]
    log = [10, 11, 12, 13, 14]  # all five out before the first arrives: 4 wait behind it
    assert soak.backlog_max(publish, log) == 4
    assert soak.backlog_max([0, 10, 20], [1, 11, 21]) == 0
    assert soak.backlog_max([], []) == 0


def test_markdown_table_prints_missing_figures_as_dashes(soak):
    text = soak.markdown_table(["a", "b", "c"], [[1.23456, None, math.nan], [12345.6, "x", 3]])
    assert text.splitlines()[2] == "| 1.235 | - | - |"
    assert text.splitlines()[3] == "| 12346 | x | 3 |"
