"""An rclpy test harness: a fresh Context on its own ROS domain, and spin-until helpers."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.node import Node

from virdas_ros.ros.dds_profile import use_graph_dds_profile
from virdas_ros.ros.executors import handles_message_info, make_executor, needs_message_info


@contextlib.contextmanager
def free_domain_id() -> Iterator[int]:
    """Reserve a ROS domain id (1..100) that no other process on this host holds.

    ros-domain-coordinator holds a TCP port per id for as long as the context lasts,
    so two tests, or two CI runs on one machine, never share a domain.
    """
    from domain_coordinator import domain_id

    with domain_id() as reserved:
        yield reserved


@dataclass
class RosTestGraph:
    """Nodes and an executor on one private context; see :func:`ros_graph`."""

    context: Context
    domain_id: int
    executor: Executor
    nodes: list[Node] = field(default_factory=list)

    def add_node(self, node: Node) -> Node:
        if needs_message_info(node) and not handles_message_info(self.executor):
            # a session recorder joins: every node moves to an executor that serves its callbacks
            previous, self.executor = self.executor, make_executor(self.context, message_info=True)
            for existing in self.nodes:
                previous.remove_node(existing)
                self.executor.add_node(existing)
            previous.shutdown()
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def create_node(self, name: str, **kwargs) -> Node:
        return self.add_node(Node(name, context=self.context, **kwargs))

    def spin_until(self, condition: Callable[[], bool], timeout_s: float = 10.0) -> bool:
        """Spin the executor until ``condition()`` is true or the deadline passes.

        Returns the final value of the condition, so tests read
        ``assert graph.spin_until(lambda: len(received) == 3)``.
        """
        return spin_until(self.executor, condition, timeout_s)

    def spin_for(self, duration_s: float) -> None:
        """Spin for a fixed time, for tests that assert that something does NOT happen."""
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, deadline - time.monotonic())))

    def env(self) -> dict[str, str]:
        """Environment for a subprocess that must join this graph's domain."""
        environment = dict(os.environ)
        environment["ROS_DOMAIN_ID"] = str(self.domain_id)
        environment.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        return environment


def spin_until(
    executor: Executor, condition: Callable[[], bool], timeout_s: float = 10.0
) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        remaining_s = deadline - time.monotonic()
        if remaining_s <= 0:
            return bool(condition())
        executor.spin_once(timeout_sec=min(0.05, remaining_s))
    return True


@contextlib.contextmanager
def ros_graph() -> Iterator[RosTestGraph]:
    """A private rclpy context on a reserved domain, with an executor; all torn down after."""
    with free_domain_id() as domain_id:
        context = Context()
        use_graph_dds_profile()  # as every node of the graph does (a no-op after this process's first participant)
        rclpy.init(context=context, domain_id=domain_id)
        executor = make_executor(context)
        graph = RosTestGraph(context=context, domain_id=domain_id, executor=executor)
        try:
            yield graph
        finally:
            for node in graph.nodes:
                graph.executor.remove_node(node)
                node.destroy_node()
            graph.executor.shutdown()
            rclpy.try_shutdown(context=context)
