"""The one place that chooses the rclpy executor every node, the composed graph and the test harness spin on.

``VIRDAS_EXECUTOR`` selects it: ``single`` (rclpy's ``SingleThreadedExecutor``, the test harness's
default) or ``events`` (``rclpy.experimental.events_executor.EventsExecutor``, Jazzy rclpy 7.1: a C++
event queue instead of a wait set rebuilt in Python on every wake-up), the default of node processes
(``NODE_PROCESS_EXECUTOR``) and of the composed graph (``COMPOSED_EXECUTOR``). bench/executor_bench.py
and bench/graph_latency.py measure both; docs/benchmarks.md gives the figures: one process per node,
the EventsExecutor takes the physics from 0.74 to 0.45 of a core beside 1 kHz part states. The test
harness stays single-threaded: its tests count a node's outputs per input in the order a
SingleThreadedExecutor delivers them (on the EventsExecutor the spring of a glove's grasp can arrive
while the test waits for the next hand pose's, and a stiffness-controller test counts two there).

One exception whatever the choice: rclpy 7.1's EventsExecutor fails on a subscription whose
callback takes a ``MessageInfo`` (``SystemError: null argument to internal routine`` at the first
message), which the session recorder needs for the receive time and the publication sequence
number. A node that declares ``NEEDS_MESSAGE_INFO = True`` is spun by a SingleThreadedExecutor.
"""

from __future__ import annotations

import os

from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor

from virdas_ros.core.errors import InputError

EXECUTOR_ENV = "VIRDAS_EXECUTOR"
EXECUTORS = ("single", "events")
DEFAULT_EXECUTOR = "single"
# The composed graph (virdas_ros/session/graph.py) runs on the EventsExecutor: its recorder is not on the
# executor but polled by a thread of its own, and the other nodes held up there.
COMPOSED_EXECUTOR = "events"
# A node process (ros/node_main.run_node) runs on it too, unless the node takes MessageInfo callbacks.
NODE_PROCESS_EXECUTOR = "events"


def needs_message_info(node: object) -> bool:
    """Whether ``node`` takes MessageInfo callbacks (declared by the class: it may subscribe later)."""
    return bool(getattr(node, "NEEDS_MESSAGE_INFO", False))


def handles_message_info(executor: Executor) -> bool:
    return isinstance(executor, SingleThreadedExecutor)


def executor_kind(kind: str | None = None) -> str:
    """``kind``, else ``VIRDAS_EXECUTOR``, else the default; InputError for an unknown name."""
    kind = kind or os.environ.get(EXECUTOR_ENV) or DEFAULT_EXECUTOR
    if kind not in EXECUTORS:
        raise InputError(f"{EXECUTOR_ENV}={kind!r}: expected one of {', '.join(EXECUTORS)}")
    return kind


def make_executor(context: Context | None = None, kind: str | None = None, message_info: bool = False,
                  default: str = DEFAULT_EXECUTOR) -> Executor:
    """A new executor on ``context`` (rclpy's default context when None): ``kind``, else
    ``VIRDAS_EXECUTOR``, else ``default``; ``message_info``: it will spin a node with MessageInfo
    callbacks (then single-threaded, see above)."""
    if executor_kind(kind or os.environ.get(EXECUTOR_ENV) or default) == "events" and not message_info:
        from rclpy.experimental.events_executor import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)
