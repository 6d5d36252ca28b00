"""A cached compiled function that calls another module's compiled function compiles anew when that
module changes (numba alone would load its old machine code)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

CALLEE = """from numba import njit


@njit(cache=True)
def value():
    return {value}
"""
CALLER = """from numba import njit

import callee
from virdas_ros.physics.numba_cache import depends_on


@njit(cache=True)
def twice():
    return 2 * callee.value()


{depends}
"""


def run(folder: Path) -> int:
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), str(REPO)])}
    result = subprocess.run([sys.executable, "-c", "import caller; print(caller.twice())"], cwd=folder, env=environment,
                            capture_output=True, text=True, timeout=120, check=True)
    return int(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("depends, after_change", [
    ("depends_on((twice,), callee)", 10),
    # the reason for depends_on: if this case starts failing, numba tracks the callee itself
    ("", 2),
], ids=["with depends_on: compiled anew", "numba alone: the caller's old code"])
def test_a_change_in_a_called_module_reaches_the_cached_caller_only_with_depends_on(tmp_path, depends, after_change):
    (tmp_path / "caller.py").write_text(CALLER.format(depends=depends), encoding="utf-8")
    (tmp_path / "callee.py").write_text(CALLEE.format(value=1), encoding="utf-8")
    assert run(tmp_path) == 2
    (tmp_path / "callee.py").write_text(CALLEE.format(value=5), encoding="utf-8")
    assert run(tmp_path) == after_change
