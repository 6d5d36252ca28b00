"""A node's side of the lockstep barrier: acknowledging what it has acted on (docs/simulated-time.md)."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from rclpy.node import Node

from virdas_msgs.msg import LockstepAck
from virdas_ros.ros.topics import LOCKSTEP_ACK, LOCKSTEP_QOS


class LockstepAcknowledger:
    """Publishes ``node``'s acknowledgements on /lockstep/ack; announces ``topics`` (stamp 0) when made.

    ``topics`` are resolved topic names, those of the node's own subscriptions (so that a remapped
    input is acknowledged under the name the player publishes it on).
    """

    def __init__(self, node: Node, topics: list[str]) -> None:
        self._publisher = node.create_publisher(LockstepAck, LOCKSTEP_ACK, LOCKSTEP_QOS)
        self._node_name = node.get_name()
        for topic in topics:
            self.ack(topic, Time())

    def ack(self, topic: str, stamp: Time, part_states_stamp: Time | None = None) -> None:
        message = LockstepAck(node=self._node_name, topic=topic, stamp=stamp)
        if part_states_stamp is not None:
            message.part_states_stamp = part_states_stamp
        self._publisher.publish(message)

    def destroy(self, node: Node) -> None:
        node.destroy_publisher(self._publisher)
