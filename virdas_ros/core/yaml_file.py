"""Reading a YAML file of the project (a scene, an assembly, relations) with errors that name the file,
and the numbers in it."""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from virdas_ros.core.errors import SceneError


def read_yaml_file(path: str | Path, what: str = "file") -> object:
    """The YAML content of ``path``; SceneError naming the file (``what`` it is, e.g. "scene file")
    for a missing or unreadable file or malformed YAML, with the line and column of the fault."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise SceneError(f"{path}: cannot read the {what}: {error}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or "invalid syntax"
        raise SceneError(f"{path}: malformed YAML{where}: {problem}") from None


def yaml_number(value: object, what: str, error: type[Exception] = SceneError) -> float:
    """``value`` read from YAML as a finite float; ``error`` naming ``what`` for a bool, a non-number
    or a non-finite value (an integer beyond the float range, YAML 10**400, counts as infinite)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{what}: expected a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise error(f"{what}: expected a finite number, got {value!r}")
    return number


def yaml_numbers(value: object, count: int, what: str, error: type[Exception] = SceneError) -> list[float]:
    """A YAML list of ``count`` numbers, each checked by :func:`yaml_number`."""
    if not isinstance(value, (list, tuple)) or len(value) != count:
        raise error(f"{what}: expected a list of {count} numbers, got {value!r}")
    return [yaml_number(x, what, error) for x in value]
