"""Fuzz tests: make the shared strategies importable and print how many hostile inputs were tried."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _hostile import COUNTS  # noqa: E402


def pytest_terminal_summary(terminalreporter):
    if not COUNTS:
        return
    terminalreporter.section("hostile inputs tried")
    for name, count in sorted(COUNTS.items()):
        terminalreporter.write_line(f"{name:<48} {count:>6}")
    total = sum(count for name, count in COUNTS.items() if "of which" not in name)
    terminalreporter.write_line(f"{'total':<48} {total:>6}")
