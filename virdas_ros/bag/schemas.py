"""Message definitions for MCAP ``ros2msg`` schemas, built from installed .msg files the way rosbag2 does."""

from __future__ import annotations

import json
import os
import re
import sys
from functools import cache
from pathlib import Path

from virdas_ros.core.errors import BagError

MSG_DELIMITER = "=" * 80 + "\n"
# A field's type at the start of a line ("foo_msgs/Bar" in "foo_msgs/Bar[] bar"), as rosbag2 matches it.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})


def share_directories() -> list[Path]:
    """Where interface packages are installed: AMENT_PREFIX_PATH entries, $VIRTUAL_ENV, sys.prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [p for p in (os.environ.get("VIRTUAL_ENV"), sys.prefix) if p]
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share"
        if share.is_dir() and share not in seen:
            seen.append(share)
    return seen


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """(package, namespace, name) of ``pkg/msg/Name`` or ``pkg/Name``."""
    parts = type_name.split("/")
    if len(parts) == 2 and all(parts):
        return parts[0], "msg", parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise BagError(f"message type {type_name!r} is not of the form pkg/msg/Name")


def _interface_file(type_name: str, extension: str) -> Path | None:
    package, namespace, name = split_type_name(type_name)
    for share in share_directories():
        candidate = share / package / namespace / f"{name}{extension}"
        if candidate.is_file():
            return candidate
    return None


def msg_dependencies(text: str, package: str) -> set[str]:
    """Non-primitive field types of a .msg text, as ``pkg/Name`` (bare names are in ``package``)."""
    dependencies: set[str] = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        dependencies.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return dependencies


@cache
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name``: its .msg text, then every dependency once,
    depth first in sorted order, each after an 80-``=`` line and ``MSG: pkg/Name``.

    Raises:
        BagError: the type or one of its dependencies has no installed .msg file.
    """
    seen: set[str] = set()

    def append(dependency_name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f"message definition of {type_name!r} nests too deeply")
        path = _interface_file(dependency_name, ".msg")
        if path is None:
            raise BagError(f"no .msg definition of {dependency_name!r} installed (searched "
                           f"{', '.join(str(s) for s in share_directories()) or 'no share directories'})")
        text = path.read_text(encoding="utf-8")
        result = text
        for dependency in sorted(msg_dependencies(text, split_type_name(dependency_name)[0])):
            if dependency not in seen:
                seen.add(dependency)
                result += "\n" + MSG_DELIMITER + f"MSG: {dependency}\n" + append(dependency, depth - 1)
        return result

    return append(type_name, 50)


@cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash of an installed type, from its .json, or '' if unknown."""
    try:
        path = _interface_file(type_name, ".json")
    except BagError:
        return ""
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (OSError, ValueError):
        return ""
    package, namespace, name = split_type_name(type_name)
    full_name = f"{package}/{namespace}/{name}"
    return next((h.get("hash_string", "") for h in hashes if h.get("type_name") == full_name), "")
