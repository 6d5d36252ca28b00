"""Taking (or looking for) the messages already waiting on a subscription, for callbacks that keep only the newest state.

An rclpy executor takes one message per subscription each time it wakes up. A node whose wake-ups
are slower than its input (a physics tick of 10 ms against wrenches at 1 kHz) then works through
an ever older queue: the force it applies is seconds stale. A callback that only records state
(the held wrench, the latest part state) can instead take everything waiting and apply it in
order, cheaply, so that it always acts on the newest message.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription

# Taken in one callback at most: a bound on the callback's time, not a limit met in practice.
MAX_TAKEN = 1000


def take_waiting(subscription: Subscription, limit: int = MAX_TAKEN) -> Iterator[Any]:
    """The messages waiting on ``subscription`` (deserialized), oldest first, at most ``limit``; none once its
    destruction was requested (rclpy's EventsExecutor still delivers a message it had queued for a subscription
    its node has destroyed since, and the callback must not fail on taking the next)."""
    for _ in range(limit):
        try:
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        except _rclpy.InvalidHandle:
            return
        if taken is None:
            return
        yield taken[0]


def take_waiting_received(subscription: Subscription, limit: int = MAX_TAKEN) -> Iterator[tuple[Any, int]]:
    """As :func:`take_waiting`, each message with the time its DDS reader received it [ns, CLOCK_REALTIME]."""
    for _ in range(limit):
        with subscription.handle:
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if taken is None:
            return
        yield taken[0], int(taken[1]["received_timestamp"])


def take_each_waiting(subscriptions: Iterable[tuple[Subscription, Callable[[Any], None]]]) -> None:
    """Give each (subscription, handler) pair's handler every message already waiting on the subscription, in order."""
    for subscription, handle in subscriptions:
        for waiting in take_waiting(subscription):
            handle(waiting)


def subscription_taking_waiting(node: Node, message_type: type, topic: str, handle: Callable[[object], None],
                                qos: QoSProfile, after: Callable[[], None] | None = None,
                                raw: bool = False) -> Subscription:
    """A subscription whose callback gives ``handle`` its message and then every one already waiting
    behind it, in order: at one message per executor wake-up a busy node would act on an ever older one.
    ``after`` (if given) runs once the callback has taken them all; ``raw``: the messages as serialized bytes."""
    subscription: Subscription

    def callback(message: object) -> None:
        handle(message)
        for waiting in take_waiting(subscription):
            handle(waiting)
        if after is not None:
            after()
    subscription = node.create_subscription(message_type, topic, callback, qos, raw=raw)
    return subscription


def message_waiting(subscription: Subscription, context: Context) -> bool:
    """Whether a message has arrived on ``subscription`` that no callback has taken yet (nothing is taken).

    rclpy has no public call for this; a one-entity wait set with a zero timeout answers it
    without taking the message from the executor that serves the subscription.
    """
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)
    with subscription.handle:
        wait_set.clear_entities()
        wait_set.add_subscription(subscription.handle)
        wait_set.wait(0)
        return subscription.handle.pointer in wait_set.get_ready_entities("subscription")


# A polled stream keeps only its newest message: older ones are replaced, never queued.
NEWEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)


class PolledStreams:
    """Subscriptions that no executor serves: the node takes the newest message when it wants one.

    An executor takes every message of the nodes it spins, and rclpy's SingleThreadedExecutor wakes up,
    at a cost of a few hundred microseconds in Python, for each: part states at 1 kHz would keep a node
    that acts at 100 Hz busy with wake-ups for states it never reads. These subscriptions belong to a
    node of their own (``<name>_streams``, without parameter services or /rosout) that no executor
    spins; the topic is resolved by the owning node, so its remappings hold.
    """

    def __init__(self, owner: Node) -> None:
        self._owner = owner
        self.node = Node(f"{owner.get_name()}_streams", context=owner.context, namespace=owner.get_namespace(),
                         start_parameter_services=False, enable_rosout=False)

    def subscribe(self, message_type: type, topic: str, raw: bool = False, qos: QoSProfile = NEWEST_QOS) -> Subscription:
        return self.node.create_subscription(message_type, self._owner.resolve_topic_name(topic), _untaken, qos, raw=raw)

    def destroy(self) -> None:
        self.node.destroy_node()


def take_newest(subscription: Subscription, limit: int = 8) -> Any:
    """The newest message waiting on ``subscription`` (taken with every older one), or None.

    ``limit`` bounds the takes: a depth-1 stream holds one at most, unless one arrives meanwhile."""
    newest = None
    for taken in take_waiting(subscription, limit):
        newest = taken
    return newest


def _untaken(message: object) -> None:
    """The callback of a polled subscription: never called, no executor spins its node."""
