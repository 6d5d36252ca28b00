"""Message types by name and messages as plain data (rosidl_runtime_py is not on PyPI)."""

from __future__ import annotations

import importlib
import math
from typing import Any

from virdas_ros.core.errors import InputError


def message_type_from_name(type_name: str) -> type:
    """Return the Python class of a ROS message type.

    Args:
        type_name: ``pkg/msg/Name`` (as the graph reports it) or ``pkg/Name``.

    Raises:
        InputError: the name is malformed or the type is not installed.
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        package, name = parts
    elif len(parts) == 3 and parts[1] == "msg":
        package, _, name = parts
    else:
        raise InputError(f"message type {type_name!r} is not of the form pkg/msg/Name")
    try:
        module = importlib.import_module(f"{package}.msg")
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise InputError(f"message type {type_name!r} is not installed") from None


def message_type_name(message_or_class: Any) -> str:
    """Return ``pkg/msg/Name`` of a message instance or class."""
    cls = message_or_class if isinstance(message_or_class, type) else type(message_or_class)
    package = cls.__module__.split(".")[0]
    return f"{package}/msg/{cls.__name__}"


def is_message(value: Any) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def message_to_dict(message: Any) -> dict[str, Any]:
    """Convert a message to nested dicts and lists of plain Python values, fields in order."""
    result: dict[str, Any] = {}
    for field_name in message.get_fields_and_field_types():
        result[field_name] = _value_to_plain(getattr(message, field_name))
    return result


def _value_to_plain(value: Any) -> Any:
    if is_message(value):
        return message_to_dict(value)
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        items = value.tolist() if hasattr(value, "tolist") else value
        return [_value_to_plain(item) for item in items]
    return value


def message_to_yaml(message: Any, indent: int = 0) -> str:
    """Render a message as YAML text the way ``ros2 topic echo`` does."""
    lines: list[str] = []
    _append_yaml(message_to_dict(message), indent, lines)
    return "\n".join(lines)


def _format_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, str):
        return repr(value) if (value == "" or value.strip() != value or ":" in value) else value
    return str(value)


def _append_yaml(data: Any, indent: int, lines: list[str]) -> None:
    pad = " " * indent
    for key, value in data.items():
        if isinstance(value, dict):
            lines.append(f"{pad}{key}:")
            _append_yaml(value, indent + 2, lines)
        elif isinstance(value, list):
            if not value:
                lines.append(f"{pad}{key}: []")
            elif all(not isinstance(item, dict) for item in value):
                lines.append(f"{pad}{key}:")
                lines.extend(f"{pad}- {_format_scalar(item)}" for item in value)
            else:
                lines.append(f"{pad}{key}:")
                for item in value:
                    sub: list[str] = []
                    _append_yaml(item, indent + 2, sub)
                    sub[0] = f"{pad}- " + sub[0][indent + 2 :]
                    lines.extend(sub)
        else:
            lines.append(f"{pad}{key}: {_format_scalar(value)}")
