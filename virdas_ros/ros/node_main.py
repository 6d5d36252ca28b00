"""The Jazzy entry-point idiom shared by every node's main()."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from virdas_ros.core.errors import VirdasError


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy with ``args`` (``--ros-args`` included), spin the node, shut down cleanly.

    A VirdasError raised while the node is built (a bad parameter, an unreadable
    scene) is printed as one line and gives exit code 2 instead of a traceback.
    """
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except VirdasError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
