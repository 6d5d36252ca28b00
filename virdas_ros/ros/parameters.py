"""Declaring checked node parameters: numbers that accept integers, number lists, 3-vectors, choices,
and the settings every input driver (tracker, glove) shares."""

from __future__ import annotations

import math
from typing import NamedTuple

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from virdas_ros.core.errors import InputError


def declare_number(node: Node, name: str, default: float) -> float:
    """A numeric parameter that also accepts an integer (``rate_hz:=100``)."""
    value = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"parameter {name} must be a number, got {value!r}")
    return float(value)


def declare_numbers(node: Node, name: str, default: list[float]) -> tuple[float, ...]:
    """A numeric array parameter that also accepts integers (``start_m:=[0, 0, 1]``)."""
    values = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
    if isinstance(values, (str, bytes, bool, int, float)) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        raise InputError(f"parameter {name} must be a list of numbers, got {values!r}")
    return tuple(float(v) for v in values)


def declare_vector3(node: Node, name: str, default: list[float]) -> tuple[float, float, float]:
    """A parameter of three numbers (a position), integers accepted (``start_m:=[0, 0, 1]``)."""
    values = declare_numbers(node, name, default)
    if len(values) != 3:
        raise InputError(f"parameter {name} must be a list of 3 numbers, got {list(values)!r}")
    return values[0], values[1], values[2]


def declare_choice(node: Node, name: str, default: str, choices: tuple[str, ...]) -> str:
    """A string parameter that must be one of ``choices``."""
    value = node.declare_parameter(name, default).value
    if value not in choices:
        raise InputError(f"parameter {name} must be one of {', '.join(choices)}, got {value!r}")
    return value


DRIVER_SOURCES = ("relay", "file", "synthetic")
STAMP_SOURCES = ("receive", "device")


class DriverSettings(NamedTuple):
    """What an input driver publishes from and how (docs/bags-and-drivers.md)."""

    source: str
    frame_id: str
    rate_hz: float
    stamp_source: str
    loop: bool


def declare_driver_settings(node: Node, frame_id: str) -> DriverSettings:
    """The parameters every input driver has: ``source`` (DRIVER_SOURCES, default synthetic),
    ``frame_id``, ``rate_hz`` (finite, > 0), ``stamp_source`` (STAMP_SOURCES) and ``loop``."""
    source = declare_choice(node, "source", "synthetic", DRIVER_SOURCES)
    frame = node.declare_parameter("frame_id", frame_id).value
    rate_hz = declare_number(node, "rate_hz", 100.0)
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise InputError(f"parameter rate_hz must be finite and > 0, got {rate_hz}")
    stamp_source = declare_choice(node, "stamp_source", "receive", STAMP_SOURCES)
    loop = bool(node.declare_parameter("loop", False).value)
    return DriverSettings(source, frame, rate_hz, stamp_source, loop)


def declare_input_file(node: Node, what: str) -> str:
    """The ``file`` parameter of a driver whose source is "file"; it must name ``what``."""
    path = node.declare_parameter("file", "").value
    if not path:
        raise InputError(f"parameter file must name {what} when source is 'file'")
    return path
