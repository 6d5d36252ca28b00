"""The part states a stiffness controller reads: every arrival timed, only the newest array decoded, when read.

The physics publishes part states at up to 1 kHz and the controller acts at the hand's rate. Each
array's arrival feeds the loop-delay estimate (``core/hand_loop.LoopDelayEstimate``: the states'
interval and age), but only the newest is decoded, when the controller reads the states.

- Live, the subscription belongs to a node no executor spins (``PolledStreams``): the arrays waiting
  are taken when the states are read, each with its DDS receive time. A SingleThreadedExecutor's
  wake-up for each of 1000 arrays a second would cost the controller about a third of a core.
- On simulated time the arrays come through the node's executor in order (the controller takes the
  ones waiting before each hand pose: docs/simulated-time.md), timed by the node's simulated clock.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from rclpy.node import Node
from rclpy.subscription import Subscription

from virdas_msgs.msg import PartStateArray
from virdas_ros.core.grasp_selection import PartSample
from virdas_ros.core.hand_loop import LoopDelayEstimate
from virdas_ros.ros.stiffness_messages import StiffnessOutputs, read_part_samples
from virdas_ros.ros.subscriptions import PolledStreams, take_waiting_received
from virdas_ros.ros.topics import PART_STATES, STREAM_QOS


class PartStateIntake:
    """``samples()``: each known part's newest valid state; rejections go to ``out`` once per part and kind."""

    def __init__(self, node: Node, delay: LoopDelayEstimate, known_parts: Mapping[str, object], out: StiffnessOutputs,
                 polled: bool) -> None:
        self._node, self._delay, self._known_parts, self._out = node, delay, known_parts, out
        self._newest: bytes | None = None  # not read yet
        self.received = 0
        """Arrays that have come so far (live: taken by a read)."""
        self._samples: dict[str, PartSample] = {}
        self._polled = PolledStreams(node) if polled else None
        self.subscription: Subscription = (
            self._polled.subscribe(PartStateArray, PART_STATES, raw=True, qos=STREAM_QOS) if self._polled is not None
            else node.create_subscription(PartStateArray, PART_STATES, self.on_message, STREAM_QOS, raw=True))
        self._now_ns: Callable[[], int] = lambda: node.get_clock().now().nanoseconds

    def on_message(self, data: bytes, received_ns: int | None = None) -> None:
        """An array has come (at ``received_ns`` on the node's clock; now if None)."""
        if self._delay.part_states_came((self._now_ns() if received_ns is None else received_ns) * 1e-9):
            self._node.get_logger().info("part states are back: stiffness tuning and the delay estimate resume")
        self._newest = data
        self.received += 1

    def samples(self) -> dict[str, PartSample]:
        if self._polled is not None:
            self._take_polled()
        data, self._newest = self._newest, None
        stamp, rejected = read_part_samples(data, self._known_parts, self._samples) if data is not None else (None, [])
        for text, key in rejected:
            self._out.reject(text, stamp, once=key)
        return self._samples

    def last_read(self) -> dict[str, PartSample]:
        """The states as the last ``samples()`` read them (nothing taken, nothing decoded)."""
        return self._samples

    def _take_polled(self) -> None:
        for data, received_ns in take_waiting_received(self.subscription):  # CLOCK_REALTIME: a live node's clock
            self.on_message(data, received_ns)

    def destroy(self) -> None:
        if self._polled is not None:
            self._polled.destroy()
