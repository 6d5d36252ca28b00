"""The bag player's lockstep barrier without ROS: which nodes acknowledge which topics, and who lags.

In a simulated-time replay the player advances ``/clock`` and publishes each recorded message only
once every node that acknowledges the topic has acted on what was sent before (docs/simulated-time.md).
A node announces itself with an acknowledgement of stamp 0 for every topic it acknowledges; a node
restarted under the same name announces itself again and so starts over from 0.

``AckTable`` holds the acknowledgements, ``LockstepBarrier`` the player's waits on them, and
``LockstepSchedule`` the clock steps the player publishes between the recorded messages.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Iterator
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


NODES_WAIT_S = 5.0
"""How often [s] a player waiting for the session's nodes to announce themselves says whom it waits for."""

ANNOUNCE_SETTLE_S = 0.2
"""Once the nodes are there, the player listens until no announcement came for this long [s]: a node
announces each topic it acknowledges in turn."""

LONG_WAIT_S = 10.0
"""A barrier wait longer than this [s] is reported, with the nodes it waits for."""


class LockstepBarrier:
    """The player's waits on the graph (see the module docstring), on an :class:`AckTable` fed by another thread.

    ``stop`` ends every wait; ``paused()`` holds the barrier closed; ``alive_nodes()`` are the nodes
    still in the graph (those publishing acknowledgements); ``warn_missing(text)`` says which of the
    session's nodes have not announced themselves yet, ``warn_lagging(text)`` whom a long wait waits for.
    ``nudge_s`` [s]: how often a waiting barrier looks again without news.
    """

    def __init__(self, acks: AckTable, stop: threading.Event, nudge_s: float, paused: Callable[[], bool],
                 alive_nodes: Callable[[], set[str]], warn_missing: Callable[[str], None],
                 warn_lagging: Callable[[str], None]) -> None:
        self.acks, self.stop, self.nudge_s = acks, stop, nudge_s
        self.paused, self.alive_nodes = paused, alive_nodes
        self.warn_missing, self.warn_lagging = warn_missing, warn_lagging

    def wait_for_nodes(self, wanted: Iterable[str]) -> bool:
        """Block until the ``wanted`` nodes have announced themselves, and their announcements have settled;
        False if stopped."""
        wanted, acks = set(wanted), self.acks
        waited_s = 0.0
        while not acks.wait_until(lambda: self.stop.is_set() or wanted <= acks.nodes(), NODES_WAIT_S):
            waited_s += NODES_WAIT_S
            self.warn_missing(f"lockstep: waiting for {', '.join(sorted(wanted - acks.nodes()))} ({waited_s:.0f} s); "
                              "start them with use_sim_time:=true")
        heard = len(acks)
        while not self.stop.wait(ANNOUNCE_SETTLE_S) and len(acks) != heard:
            heard = len(acks)
        return not self.stop.is_set()

    def wait(self, topic: str, stamp_ns: int, republish: Callable[[], None], part_states_topic: str | None = None) -> bool:
        """Block until every node acknowledging ``topic`` has acted on ``stamp_ns`` [ns] (and, with
        ``part_states_topic``, for the clock, every node acknowledging part states has acted on the newest
        the physics published); False if stopped.

        A node that announces itself meanwhile (restarted, or late) has not seen the message: it is sent
        again (``republish``) then, and every ``nudge_s`` until that node acts on it (its subscription may
        match after the first). Every ``nudge_s`` the nodes that have left the graph are forgotten, and a
        long wait says whom it waits for.
        """
        acks = self.acks

        def lagging() -> list[str]:
            behind = acks.lagging(topic, stamp_ns)
            if behind or part_states_topic is None:
                return behind
            return acks.lagging(part_states_topic, acks.newest_part_states_ns(topic))

        watched = (topic,) if part_states_topic is None else (topic, part_states_topic)

        def rejoins() -> int:
            return sum(acks.rejoins(name) for name in watched)

        announcements = rejoins()
        rejoined = False
        waited_s = 0.0
        while True:
            acks.wait_until(lambda: self.stop.is_set() or rejoins() != announcements
                            or (not self.paused() and not lagging()), self.nudge_s)
            if self.stop.is_set():
                return False
            if rejoins() != announcements:
                announcements, rejoined = rejoins(), True
                republish()
                continue
            if self.paused():
                continue
            if not lagging():
                return True
            waited_s += self.nudge_s
            acks.forget(acks.nodes() - self.alive_nodes())
            if rejoined:
                republish()
            if lagging() and waited_s >= LONG_WAIT_S:
                self.warn_lagging(f"lockstep: waiting {waited_s:.0f} s for {', '.join(lagging())} to act on "
                              f"{topic} at {stamp_ns * 1e-9:.3f} s")


class LockstepSchedule:
    """Where a lockstep replay's clock goes [ns]: from the recording's start in steps of ``step_ns``, each
    recorded message published once the clock has reached its time.

    A gap longer than ``max_gap_ns`` before a message is a break in the recording's clock, not a
    stretch to simulate: the clock jumps to a step before it. ``hold_inputs`` lets the clock run on while
    the recorded messages wait; a loop's next pass starts a step after the last one ended.
    ``clock_ns`` is the clock planned last (the player publishes each before it plans the next).
    """

    def __init__(self, bag_start_ns: int, step_ns: int, max_gap_ns: int) -> None:
        self.bag_start_ns, self.step_ns, self.max_gap_ns = bag_start_ns, step_ns, max_gap_ns
        self.input_offset_ns = 0  # recorded messages are due this much later on the clock
        self.clock_ns = bag_start_ns

    def hold_inputs(self, duration_ns: int) -> None:
        """Every later recorded message comes ``duration_ns`` later on the clock (a tracker and glove silent that long)."""
        self.input_offset_ns += duration_ns

    def start_pass(self) -> int:
        """The first clock of a pass through the recording."""
        self.clock_ns = self.bag_start_ns + self.input_offset_ns
        return self.clock_ns

    def skip_gap(self, log_time_ns: int) -> int | None:
        """The gap [ns] skipped before the message logged at ``log_time_ns`` (None: none, the clock steps to it)."""
        gap_ns = log_time_ns + self.input_offset_ns - self.clock_ns
        if gap_ns <= self.max_gap_ns:
            return None
        self.clock_ns += gap_ns - self.step_ns
        return gap_ns

    def next_clock_ns(self, log_time_ns: int) -> int | None:
        """The next clock before the message logged at ``log_time_ns`` is due; None once it is due (its due time
        is looked at anew each step: ``hold_inputs`` may move it)."""
        if log_time_ns + self.input_offset_ns <= self.clock_ns:
            return None
        self.clock_ns += self.step_ns
        return self.clock_ns

    def next_pass(self) -> None:
        """Loop: the next pass's messages are due from a step after this pass's last clock."""
        self.input_offset_ns = self.clock_ns + self.step_ns - self.bag_start_ns

    def tail(self, tail_ns: int) -> Iterator[int]:
        """The clocks that run on ``tail_ns`` past the last message."""
        end_ns = self.clock_ns + tail_ns
        while self.clock_ns < end_ns:
            self.clock_ns += self.step_ns
            yield self.clock_ns
