"""Ctrl-C (or SIGTERM) in `virdas run` ends the session as its planned end would: exit 0, the recording closed, a summary."""

from __future__ import annotations

import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from virdas_ros.bag.reader import BagReader

REPOSITORY = Path(__file__).resolve().parents[2]
VIRDAS = Path(sys.executable).with_name("virdas")


def read_until(process: subprocess.Popen, marker: str, timeout_s: float) -> list[str]:
    """The process's output lines up to the first that contains ``marker`` (AssertionError at the deadline)."""
    lines: list[str] = []
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if selector.select(timeout=max(0.0, deadline - time.monotonic())):
            line = process.stdout.readline()
            if not line:
                break
            lines.append(line)
            if marker in line:
                return lines
    raise AssertionError(f"no line with {marker!r} within {timeout_s:g} s: {''.join(lines)[-2000:]}")


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["ctrl_c", "sigterm"])
def test_a_stop_signal_ends_the_session_with_its_recording_closed(ros_graph, tmp_path, stop_signal):
    record = tmp_path / "session.mcap"
    command = [str(VIRDAS), "run", str(REPOSITORY / "scenes" / "peg_in_hole.yaml"), "--record", str(record),
               "--duration", "120", "--quiet", "--experience-table", str(tmp_path / "experience.json")]
    process = subprocess.Popen(command, env=ros_graph.env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # The synthetic glove closes a second into the session: the graph is running and states are recorded.
        before = read_until(process, "[stiffness_controller]: grasp", 90.0)
        process.send_signal(stop_signal)
        rest, _ = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    output = "".join(before) + rest
    assert process.returncode == 0, output[-3000:]
    said = "Ctrl-C" if stop_signal == signal.SIGINT else "SIGTERM"
    assert f"stopped: {said} after" in output and f"recording: {record}" in output, output[-3000:]
    assert "Traceback" not in output and "[FATAL]" not in output and "KeyboardInterrupt" not in output, output[-3000:]
    scan = BagReader(record).scan()
    assert scan.complete and scan.topics["/parts/states"].message_count > 0
