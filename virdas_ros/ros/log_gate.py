"""Deciding before calling the logger whether a repeating message is due (one per period per call site).

rclpy's logger finds its caller (a frame walk and a dictionary of call sites) on every call, also when
``throttle_duration_sec`` then drops the message: a throttled warning on a path taken per message or per
tick costs that path on every call. ``log_due`` is a clock comparison instead; the logger is called only
when the message is due.
"""

from __future__ import annotations

import time

_GATES = "_virdas_log_gates"


def log_due(owner: object, key: str, period_s: float) -> bool:
    """True at most once per ``period_s`` [s, monotonic] for ``(owner, key)``; the first call is due."""
    gates = owner.__dict__.get(_GATES)
    if gates is None:
        gates = owner.__dict__[_GATES] = {}
    now_s = time.monotonic()
    if now_s < gates.get(key, -float("inf")):
        return False
    gates[key] = now_s + period_s
    return True
