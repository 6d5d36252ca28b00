"""Reading a YAML file of the project (a scene, an assembly, relations) with errors that name the file."""

from __future__ import annotations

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
