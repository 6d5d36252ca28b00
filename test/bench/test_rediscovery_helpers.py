"""The bookkeeping of bench/rediscovery.py: which restarts count as heard, the summary, the report (pure, no ROS)."""

import math

import pytest


def test_a_restart_counts_only_when_every_peer_is_heard_within_the_deadline(rediscovery):
    victims = [
        {"victim_built_s": 100.0, "heard_s": {"0": 0.1, "1": 0.4}, "sources": 2},   # heard all
        {"victim_built_s": 110.0, "heard_s": {"0": 0.1}, "sources": 2},             # one peer never heard
        {"victim_built_s": 120.0, "heard_s": {"0": 0.1, "1": 5.0}, "sources": 2},   # heard all, too late
        {"victim_built_s": 130.0, "heard_s": {}, "sources": 2},                     # heard nobody
    ]
    heard = [{"victim_built_s": 100.0, "heard_after_s": 0.2}, {"victim_built_s": 100.0, "heard_after_s": 0.3},
             {"victim_built_s": 110.0, "heard_after_s": 0.2},  # only one peer heard instance 110
             {"victim_built_s": 120.0, "heard_after_s": 0.1}, {"victim_built_s": 120.0, "heard_after_s": 4.5},
             {"victim_built_s": 130.0, "heard_after_s": 1.0}, {"victim_built_s": 130.0, "heard_after_s": 2.0}]
    rows = rediscovery.restart_rows(victims, heard, peers=2, deadline_s=4.0)
    assert [row["victim_hears_all_s"] for row in rows] == [0.4, None, None, None]
    assert [row["all_hear_victim_s"] for row in rows] == [0.3, None, None, 2.0]


def test_the_summary_leaves_missed_restarts_out_of_the_percentiles_and_counts_them(rediscovery):
    median, p90, largest, missed = rediscovery.summary([1.0, None, 3.0, 2.0, None])
    assert (median, largest) == pytest.approx((2.0, 3.0), rel=1e-12) and missed == 2
    assert 2.0 < p90 <= 3.0
    assert rediscovery.summary([None, None]) == [None, None, None, 2]


def test_the_report_has_a_row_per_profile_load_and_measure_and_counts_unreported_restarts(rediscovery, tmp_path):
    row = {"victim_hears_all_s": 1.5, "all_hear_victim_s": 0.5}
    results = {"machine": "test", "cpus": 2, "date": "2026-12-14", "peers": 6, "deadline_s": 4.0, "configurations": [
        {"profile": "Fast DDS defaults", "busy_loops": 0, "restarts_run": 3, "restarts_reported": 2, "rows": [row, row]},
        {"profile": "graph profile", "busy_loops": 0, "restarts_run": 2, "restarts_reported": 2, "rows": [row, row]},
    ]}
    report = rediscovery.write_report(results, tmp_path).read_text()
    lines = [line for line in report.splitlines() if line.startswith("| Fast DDS") or line.startswith("| graph")]
    assert len(lines) == 4
    assert lines[0].split("|")[3].strip() == "victim hears all"
    assert lines[0].split("|")[4].strip() == "3" and lines[0].split("|")[-2].strip() == "1"  # the unreported one is missed
    assert lines[2].split("|")[-2].strip() == "0"
    assert not math.isnan(float(lines[2].split("|")[5]))
