"""Session recorder node: records chosen topics, or all as they appear, into a rosbag2-compatible MCAP file."""

from __future__ import annotations

import datetime as dt
import re
import sys
import time
from functools import partial

from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock as ClockMessage

from virdas_ros.bag.qos import dump_offered_qos, recording_qos
from virdas_ros.bag.writer import DEFAULT_CHUNK_SIZE_BYTES, DEFAULT_FLUSH_PERIOD_S, BagWriter
from virdas_ros.core.errors import InputError, VirdasError
from virdas_ros.ros.conversions import time_to_ns
from virdas_ros.ros.messages import message_type_from_name
from virdas_ros.ros.parameters import declare_number
from virdas_ros.ros.node_main import run_node
from virdas_ros.ros.topics import CLOCK


# At most this many messages are taken per wake-up, so one flooding topic cannot starve the others.
MAX_BURST = 1000


def default_output_name() -> str:
    return f"session_{dt.datetime.now():%Y_%m_%d-%H_%M_%S}.mcap"


class SessionRecorder(Node):
    """Subscribes (raw CDR, no deserialization) and writes every message with its receive time.

    Topics are found by a discovery timer, so with ``all`` a topic that appears later is
    recorded from its first discovered publisher on. The file is finalized by
    :meth:`close` (called by ``destroy_node``, hence on SIGINT and SIGTERM through the
    Jazzy main idiom); after SIGKILL it is readable up to the last flush, at most
    ``flush_period_s`` old.
    """

    NEEDS_MESSAGE_INFO = True  # its callbacks take the MessageInfo (virdas_ros.ros.executors)

    def __init__(self, *, context=None, node_name: str = "session_recorder", **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        try:
            self.output = self.declare_parameter("output", "").value or default_output_name()
            self.requested_topics = [self._absolute(t) for t in
                                     (self.declare_parameter("topics", Parameter.Type.STRING_ARRAY).value or [])]
            self.record_all = bool(self.declare_parameter("all", False).value)
            exclude = self.declare_parameter("exclude", "").value
            try:
                self.exclude = re.compile(exclude) if exclude else None
            except re.error as error:
                raise InputError(f"parameter exclude is not a valid regular expression: {error}") from None
            self.include_hidden = bool(self.declare_parameter("include_hidden_topics", False).value)
            discovery_period_s = declare_number(self, "discovery_period_s", 0.2)
            flush_period_s = declare_number(self, "flush_period_s", DEFAULT_FLUSH_PERIOD_S)
            if not self.requested_topics and not self.record_all:
                raise InputError("nothing to record: give parameter topics (a list) or set all:=true")
            if not (discovery_period_s > 0 and flush_period_s > 0):
                raise InputError("parameters discovery_period_s and flush_period_s must be > 0 [s]")
            self.writer = BagWriter(
                self.output,
                compression=self.declare_parameter("compression", "lz4").value,
                chunk_size_bytes=int(self.declare_parameter("chunk_size_bytes", DEFAULT_CHUNK_SIZE_BYTES).value),
                flush_period_s=flush_period_s,
                overwrite=bool(self.declare_parameter("overwrite", False).value),
            )
            self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
            self.received_counts: dict[str, int] = {}
            self._channels: dict[str, int] = {}
            self._skipped: set[str] = set()
            self._own_topics = {f"{self.get_fully_qualified_name()}/{s}" for s in ("transition_event",)}
            self._recording: list[tuple[str, int, Subscription]] = []  # (topic, channel id, subscription)
            self._polled_clock_ns = 0  # poll(): the newest /clock received, on simulated time
            self._before_clock: list[tuple[str, int, bytes, dict]] = []  # received before the simulated clock started
            self.discovery_period_s = discovery_period_s
            # Discovery and flushing run on wall time: on a simulated clock that has not started (or is
            # paused) the recorder must still subscribe to new topics and keep its file safe.
            steady = RosClock(clock_type=ClockType.STEADY_TIME)
            self.create_timer(discovery_period_s, self.discover, clock=steady)
            self.create_timer(flush_period_s, self.writer.flush_if_due, clock=steady)
            self.discover()
            what = "all topics" if self.record_all else ", ".join(self.requested_topics)
            self.get_logger().info(f"recording {what} to {self.output}")
        except (ParameterException, NameValidationException) as error:  # e.g. a wrong type
            raise InputError(f"{self.get_name()}: {error}") from None

    def wants(self, topic: str) -> bool:
        """Whether this recorder records ``topic`` (given its topics, ``all`` and ``exclude``)."""
        return self._wanted(topic)

    @staticmethod
    def _absolute(topic: str) -> str:
        return topic if topic.startswith("/") else "/" + topic

    def _wanted(self, topic: str) -> bool:
        if topic in self._own_topics:
            return False
        if self.exclude is not None and self.exclude.search(topic):
            return False
        if topic in self.requested_topics:
            return True
        if not self.record_all:
            return False
        hidden = any(part.startswith("_") for part in topic.split("/"))
        return self.include_hidden or not hidden

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher and is not recorded yet."""
        if self.writer.closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._channels or topic in self._skipped or not self._wanted(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # its QoS is unknown until a publisher exists
            type_name = types[0]
            if len(types) > 1:
                self.get_logger().warning(f"topic {topic} has several types {types}; recording {type_name}")
            try:
                message_type = message_type_from_name(type_name)
            except VirdasError as error:
                self._skipped.add(topic)
                self.get_logger().error(f"not recording {topic}: {error}")
                continue
            profiles = [info.qos_profile for info in publishers]
            channel_id = self.writer.add_topic(topic, type_name, dump_offered_qos(profiles))
            self._channels[topic] = channel_id
            self.received_counts[topic] = 0
            # The callback needs the subscription: a placeholder first, replaced before anything is taken
            # (rclpy reads a callback's arity as it is set: this one gets each message's info too).
            subscription = self.create_subscription(message_type, topic, _nothing, recording_qos(profiles), raw=True)
            subscription.callback = partial(self._on_message, topic, channel_id, subscription)
            self._recording.append((topic, channel_id, subscription))
            self.get_logger().info(f"subscribed to {topic} [{type_name}]")

    def _on_message(self, topic: str, channel_id: int, subscription, data: bytes, info: dict) -> None:
        """Write the message, then every message already waiting on the same subscription: one
        executor wake-up (the costly part in rclpy) then serves a whole burst."""
        taken = (data, info)
        for _ in range(MAX_BURST):
            if taken is None or self.writer.closed:
                break
            data, info = taken
            log_time_ns = (self.get_clock().now().nanoseconds if self._use_sim_time
                           else info.get("received_timestamp") or time.time_ns())
            self._write(topic, channel_id, log_time_ns, data, info)
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, True)

    def poll(self) -> int:
        """Write every message waiting on the recorder's subscriptions, in the order received; returns how many.

        For a recorder that no executor spins, called every few milliseconds from a thread of its
        own (the composed graph's: rclpy's EventsExecutor cannot pass a message's info, and a
        SingleThreadedExecutor costs about a millisecond per wake-up with this many subscriptions).
        On simulated time each message is logged at the newest recorded /clock received before it.
        """
        batch: list[tuple[int, int, str, int, tuple[bytes, dict]]] = []
        for topic, channel_id, subscription in self._recording:
            for _ in range(MAX_BURST):
                with subscription.handle:
                    taken = subscription.handle.take_message(subscription.msg_type, True)
                if taken is None:
                    break
                batch.append((taken[1].get("received_timestamp") or 0, len(batch), topic, channel_id, taken))
        batch.sort()
        for received_ns, _, topic, channel_id, (data, info) in batch:
            if self.writer.closed:
                break
            if self._use_sim_time and topic == CLOCK:
                self._polled_clock_ns = time_to_ns(deserialize_message(data, ClockMessage).clock)
            log_time_ns = self._polled_clock_ns if self._use_sim_time else received_ns or time.time_ns()
            self._write(topic, channel_id, log_time_ns, data, info)
        return len(batch)

    def _write(self, topic: str, channel_id: int, log_time_ns: int, data: bytes, info: dict) -> None:
        """Write one message. On simulated time, messages that come before the clock has started (log time
        0) are held and written at its first time, so that the recording starts where the session does."""
        if self._use_sim_time and log_time_ns == 0:
            self._before_clock.append((topic, channel_id, data, info))
            return
        held, self._before_clock = self._before_clock, []
        for held_topic, held_channel, held_data, held_info in held:
            self._write(held_topic, held_channel, log_time_ns, held_data, held_info)
        # The DDS publication sequence number (1, 2, ... per publisher) goes into the MCAP sequence:
        # a gap in one publisher's numbers is a message lost on the way (bench/soak.py counts them).
        self.writer.write(channel_id, log_time_ns, data, info.get("source_timestamp") or log_time_ns,
                          sequence=info.get("publication_sequence_number"))
        self.received_counts[topic] += 1

    @property
    def recorded_topics(self) -> list[str]:
        return sorted(self._channels)

    def close(self) -> None:
        """Finalize the file (metadata, summary); safe to call more than once."""
        if not self.writer.closed:
            held, self._before_clock = self._before_clock, []
            for topic, channel_id, data, info in held:  # the clock never started: written at their receive time
                self.writer.write(channel_id, info.get("received_timestamp") or time.time_ns(), data,
                                  info.get("source_timestamp") or 0, sequence=info.get("publication_sequence_number"))
                self.received_counts[topic] += 1
            self.writer.close()
            text = f"recorded {self.writer.message_count} messages on {len(self._channels)} topics to {self.output}"
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after a signal the context is shut down and /rosout is gone
                print(f"[session_recorder] {text}", file=sys.stderr)

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def _nothing(data: bytes) -> None:
    """The placeholder callback of a new subscription."""


def main(args: list[str] | None = None) -> int:
    return run_node(SessionRecorder, args)


if __name__ == "__main__":
    sys.exit(main())
