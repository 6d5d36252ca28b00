"""The soak of bench/soak.py, short: 20 s, tracker at 1 kHz, every topic recorded, nothing lost.

The graph runs one process per node; each node counts its own publications
(VIRDAS_PUBLICATION_COUNTS_DIR) and the recording is read back and matched by DDS publication
sequence number. Timing, CPU and memory belong to the report (bench/soak_report.md), not here.
"""

import importlib.util
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "soak.py"
STREAMS = ("/hand/pose", "/hand/wrench", "/glove/joint_states", "/glove/grasp", "/parts/states",
           "/visualization/markers")


@pytest.fixture(scope="module")
def soak():
    spec = importlib.util.spec_from_file_location("soak", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


def test_a_short_soak_at_1_khz_loses_no_message_on_any_topic(soak, tmp_path):
    results = soak.run_soak(20.0, tmp_path / "work", tracker_rate_hz=1000.0, progress=False)
    logs = {name: (tmp_path / "work" / "logs" / f"{name}.log").read_text(errors="replace")[-2000:]
            for name in results["processes"]}
    for name, process in results["processes"].items():
        assert process["alive_at_end"], (name, logs[name])
        assert process["exit_code"] == 0 and not process["killed"], (name, process["exit_code"], logs[name])
    recording = results["recording"]
    assert recording["complete"] and not recording["problems"], recording
    assert set(soak.EXPECTED_TOPICS) <= set(results["topics"]), sorted(results["topics"])
    for topic in STREAMS:
        assert results["topics"][topic]["recorded"] > 0, (topic, results["topics"][topic])
    for row in results["publishers"]:
        assert row["beyond_count"] == 0, row  # every recorded message was counted by its publisher
        assert row["gaps"] == 0 and row["lost"] == 0, row
    assert soak.total_lost(results) == 0
    report = soak.write_report(results, tmp_path / "report")
    assert "**Lost in all: 0**" in report.read_text(encoding="utf-8")
    assert (tmp_path / "report" / "soak_rss.png").stat().st_size > 0
