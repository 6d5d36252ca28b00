"""The bag player's lockstep barrier without ROS: which nodes acknowledge which topics, and who lags.

In a simulated-time replay the player advances ``/clock`` and publishes each recorded message only
once every node that acknowledges the topic has acted on what was sent before (docs/simulated-time.md).
A node announces itself with an acknowledgement of stamp 0 for every topic it acknowledges; a node
restarted under the same name announces itself again and so starts over from 0.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass


@dataclass(frozen=True)
class Acknowledgement:
    """What ``node`` has acted on: the newest message of ``topic`` stamped ``stamp_ns`` [ns]; the physics
    also says the stamp of the newest part states it has published (``part_states_ns``, 0: none)."""

    node: str
    topic: str
    stamp_ns: int
    part_states_ns: int = 0


class AckTable:
    """The newest acknowledgement of every (node, topic), safe to update from one thread while another waits.

    :meth:`wait_until` blocks the playback thread until a condition over the table holds; every
    :meth:`record` wakes it to look again.
    """

    def __init__(self) -> None:
        self._newest: dict[tuple[str, str], Acknowledgement] = {}
        self._changed = threading.Condition()
        self._rejoins: dict[str, int] = {}  # per topic: nodes that announced themselves after acting, or late

    def record(self, ack: Acknowledgement) -> None:
        """Keep ``ack`` as the node's newest for its topic (a stamp of 0 announces, or re-announces, the node)."""
        with self._changed:
            previous = self._newest.get((ack.node, ack.topic))
            if ack.stamp_ns == 0 and (previous is None or previous.stamp_ns > 0):
                self._rejoins[ack.topic] = self._rejoins.get(ack.topic, 0) + 1
            self._newest[(ack.node, ack.topic)] = ack
            self._changed.notify_all()

    def rejoins(self, topic: str) -> int:
        """How many times a node has announced itself for ``topic`` (first, or again after a restart)."""
        with self._changed:
            return self._rejoins.get(topic, 0)

    def forget(self, nodes: set[str]) -> None:
        """Stop waiting for ``nodes`` (gone from the graph)."""
        with self._changed:
            for key in [key for key in self._newest if key[0] in nodes]:
                del self._newest[key]
            self._changed.notify_all()

    def nodes(self, topic: str | None = None) -> set[str]:
        """The nodes that acknowledge ``topic`` (every node heard from, for None)."""
        with self._changed:
            return {node for node, acked in self._newest if topic is None or acked == topic}

    def __len__(self) -> int:
        """How many (node, topic) pairs are known."""
        with self._changed:
            return len(self._newest)

    def lagging(self, topic: str, stamp_ns: int) -> list[str]:
        """The nodes acknowledging ``topic`` that have not yet acted on a message stamped ``stamp_ns``."""
        with self._changed:
            return sorted(node for (node, acked), ack in self._newest.items() if acked == topic and ack.stamp_ns < stamp_ns)

    def newest_part_states_ns(self, topic: str) -> int:
        """The newest part-states stamp announced by the nodes acknowledging ``topic`` (the clock); 0 for none."""
        with self._changed:
            return max((ack.part_states_ns for (_, acked), ack in self._newest.items() if acked == topic), default=0)

    def wait_until(self, condition, timeout_s: float) -> bool:
        """Block until ``condition()`` holds (checked at every new acknowledgement) or ``timeout_s`` passed."""
        with self._changed:
            return self._changed.wait_for(condition, timeout=timeout_s)

    def wake(self) -> None:
        """Wake a waiter to look again (a stop request, a pause)."""
        with self._changed:
            self._changed.notify_all()
