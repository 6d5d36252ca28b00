"""A cached compiled function that calls another module's compiled function compiles anew when that
module changes (numba alone would load its old machine code)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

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


def test_a_change_in_a_called_module_reaches_the_cached_caller(tmp_path):
    (tmp_path / "caller.py").write_text(CALLER.format(depends="depends_on((twice,), callee)"), encoding="utf-8")
    (tmp_path / "callee.py").write_text(CALLEE.format(value=1), encoding="utf-8")
    assert run(tmp_path) == 2
    (tmp_path / "callee.py").write_text(CALLEE.format(value=5), encoding="utf-8")
    assert run(tmp_path) == 10


def test_without_it_numba_loads_the_callers_old_code(tmp_path):
    """The reason for depends_on: if this starts failing, numba tracks the callee itself."""
    (tmp_path / "caller.py").write_text(CALLER.format(depends=""), encoding="utf-8")
    (tmp_path / "callee.py").write_text(CALLEE.format(value=1), encoding="utf-8")
    assert run(tmp_path) == 2
    (tmp_path / "callee.py").write_text(CALLEE.format(value=5), encoding="utf-8")
    assert run(tmp_path) == 2
