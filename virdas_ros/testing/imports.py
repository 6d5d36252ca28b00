"""Which heavy modules an import pulls in, seen from a fresh interpreter (the core must not load rclpy)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]


def modules_loaded_by(imported: list[str], watched: tuple[str, ...] = ("rclpy", "pybullet", "numba")) -> list[str]:
    """The ``watched`` top-level modules found in ``sys.modules`` of a new Python process after it
    imports ``imported``; AssertionError (with its stderr) if an import fails."""
    code = (f"import json, sys\nimport {', '.join(imported)}\n"
            f"print(json.dumps(sorted(n for n in {list(watched)!r} if n in sys.modules)))\n")
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPOSITORY), os.environ.get("PYTHONPATH", "")])}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environment, timeout=120,
                            check=False)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])
