"""Markdown tables for the reports (session reports and the benchmarks)."""

from __future__ import annotations

import math


def markdown_table(header: list[str], rows: list[list[object]], *, whole_from: float = math.inf) -> str:
    """A Markdown table: floats with 3 decimals (none from ``whole_from`` up in magnitude), None and NaN as a dash."""
    def cell(value: object) -> str:
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        if isinstance(value, float):
            return f"{value:.3f}" if abs(value) < whole_from else f"{value:.0f}"
        return str(value)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
