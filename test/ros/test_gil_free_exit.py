"""The native exit timer: it ends a process whose main thread holds the GIL in a C call, and a
cancelled one leaves the process alone."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent("""
    import ctypes, sys, time
    from virdas_ros.ros.gil_free_exit import ExitTimer
    timer = ExitTimer(0.3, "[WARN] [test]: stuck; exiting")
    if sys.argv[1] == "cancel":
        timer.cancel()
        time.sleep(0.8)  # longer than the timer: it must not fire
        sys.exit(3)
    ctypes.PyDLL(None).sleep(30)  # the GIL held for 30 s
    sys.exit(5)
""")


def run(mode: str) -> tuple[int, str, float]:
    started_s = time.monotonic()
    result = subprocess.run([sys.executable, "-c", SCRIPT, mode], cwd=REPO, capture_output=True, text=True, timeout=60)
    return result.returncode, result.stderr, time.monotonic() - started_s


def test_the_timer_ends_a_process_stuck_holding_the_gil_with_exit_code_0():
    code, stderr, took_s = run("hang")
    assert code == 0, stderr
    assert "[WARN] [test]: stuck; exiting" in stderr
    assert took_s < 20.0, took_s  # the stuck call alone takes 30 s


def test_a_cancelled_timer_does_not_fire():
    code, stderr, _ = run("cancel")
    assert code == 3, stderr
    assert "stuck" not in stderr
