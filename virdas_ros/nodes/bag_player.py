"""Bag player node: publishes the topics of an MCAP recording on their recorded timing (rate, loop, offset, filter,
remap, /clock, pause), or in lockstep on simulated time."""

from __future__ import annotations

import itertools
import sys
import threading
import time
from collections.abc import Callable

from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.serialization import deserialize_message
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from virdas_ros.bag.lockstep import Acknowledgement, AckTable, LockstepBarrier, LockstepSchedule
from virdas_ros.bag.playback import ClockTicker, PlaybackClock, parse_remaps
from virdas_ros.bag.qos import playback_qos
from virdas_ros.bag.reader import BagReader
from virdas_ros.core.errors import BagError, InputError, VirdasError
from virdas_ros.ros.conversions import time_to_ns
from virdas_ros.ros.messages import message_type_from_name
from virdas_ros.ros.parameters import declare_number
from virdas_ros.ros.node_main import run_node
from virdas_msgs.msg import LockstepAck
from virdas_ros.ros.topics import CLOCK, LOCKSTEP_ACK, LOCKSTEP_QOS, PART_STATES

# Sleep at most this long at a time, so that stop requests are honoured promptly.
MAX_SLEEP_S = 0.1
# The nodes of a session that a lockstep replay waits to hear from before it starts.
LOCKSTEP_NODES = ["physics", "constraint_manager", "stiffness_controller"]


class BagPlayer(Node):
    """Plays ``bag``; pause and resume with the services ``~/pause``, ``~/resume``,
    ``~/toggle_paused`` (std_srvs/Trigger) and ``~/set_paused`` (std_srvs/SetBool).

    Topics whose message type is not installed are reported and skipped; the rest play.
    ``on_finished`` is called from the playback thread when a non-looping playback ends.

    With ``lockstep`` the recording plays on simulated time (docs/simulated-time.md): the player
    publishes /clock in steps of ``lockstep_step_s`` and each recorded message once the clock has
    reached its time, and goes on only when every node acknowledging the topic (on /lockstep/ack)
    has acted on it, so the outcome does not depend on the machine's speed or load. After the last
    message the clock runs on for ``lockstep_tail_s``.
    """

    def __init__(self, *, context=None, node_name: str = "bag_player",
                 on_finished: Callable[[], None] | None = None, **kwargs) -> None:
        super().__init__(node_name, context=context, **kwargs)
        try:
            path = self.declare_parameter("bag", "").value
            if not path:
                raise InputError("parameter bag must name an MCAP file")
            rate = declare_number(self, "rate", 1.0)
            self.loop = bool(self.declare_parameter("loop", False).value)
            start_offset_s = declare_number(self, "start_offset_s", 0.0)
            if start_offset_s < 0.0:
                raise InputError(f"parameter start_offset_s must be >= 0, got {start_offset_s}")
            wanted = self.declare_parameter("topics", Parameter.Type.STRING_ARRAY).value or []
            remaps = parse_remaps(self.declare_parameter("remap", Parameter.Type.STRING_ARRAY).value or [])
            self.clock_hz = declare_number(self, "clock_hz", 0.0)
            start_paused = bool(self.declare_parameter("start_paused", False).value)
            self.delay_s = declare_number(self, "delay_s", 0.0)
            if self.delay_s < 0.0:
                raise InputError(f"parameter delay_s must be >= 0, got {self.delay_s}")
            self.lockstep = bool(self.declare_parameter("lockstep", False).value)
            self.lockstep_step_ns = int(round(declare_number(self, "lockstep_step_s", 0.01) * 1e9))
            self.lockstep_tail_ns = int(round(declare_number(self, "lockstep_tail_s", 0.0) * 1e9))
            self.lockstep_nudge_s = declare_number(self, "lockstep_nudge_s", 2.0)
            self.lockstep_max_gap_ns = int(round(declare_number(self, "lockstep_max_gap_s", 60.0) * 1e9))
            self.lockstep_nodes = list(self.declare_parameter("lockstep_nodes", LOCKSTEP_NODES).value)
            if self.lockstep_step_ns <= 0 or self.lockstep_tail_ns < 0 or self.lockstep_nudge_s <= 0.0:
                raise InputError("parameters lockstep_step_s and lockstep_nudge_s must be > 0 and lockstep_tail_s >= 0")
            self.on_finished = on_finished

            self.reader = BagReader(path)
            scan = self.reader.scan()
            for problem in scan.problems:
                self.get_logger().warning(f"{problem}")
            if not scan.complete:
                self.get_logger().warning(f"{path} is incomplete: playing its readable part "
                                          f"({scan.message_count} messages)")
            if scan.start_ns is None:
                raise BagError(f"{path} holds no readable messages")
            self.bag_start_ns = scan.start_ns + int(start_offset_s * 1e9)
            self.bag_end_ns = scan.end_ns
            wanted = {t if t.startswith("/") else "/" + t for t in wanted}
            unknown = wanted - set(scan.topics)
            if unknown:
                self.get_logger().warning(f"requested topics not in the bag: {', '.join(sorted(unknown))}")
            self.skipped_topics: dict[str, str] = {}
            self._topic_publishers = {}
            for topic, record in scan.topics.items():
                if wanted and topic not in wanted:
                    continue
                if record.serialization_format != "cdr":
                    self.skipped_topics[topic] = f"serialization format {record.serialization_format!r} is not cdr"
                else:
                    try:
                        message_type = message_type_from_name(record.type_name)
                    except VirdasError as error:
                        self.skipped_topics[topic] = str(error)
                        message_type = None
                    if message_type is not None:
                        self._topic_publishers[topic] = self.create_publisher(
                            message_type, remaps.get(topic, topic), playback_qos(record.offered_qos_profiles))
                if topic in self.skipped_topics:
                    self.get_logger().error(f"skipping topic {topic} ({record.message_count} messages): "
                                            f"{self.skipped_topics[topic]}")
            if not self._topic_publishers:
                raise BagError(f"nothing to play in {path}: no topic of an installed message type "
                               f"(skipped: {', '.join(self.skipped_topics) or 'none'})")
            self.clock_publisher = (self.create_publisher(Clock, CLOCK, QoSProfile(depth=10))
                                    if self.clock_hz > 0.0 or self.lockstep else None)
            self.acks = AckTable()
            self.clock_ns = self.bag_start_ns  # the simulated time published last (lockstep)
            self.schedule = LockstepSchedule(self.bag_start_ns, self.lockstep_step_ns, self.lockstep_max_gap_ns)
            self._types = {topic: message_type_from_name(scan.topics[topic].type_name) for topic in self._topic_publishers}
            if self.lockstep:
                self.create_subscription(LockstepAck, LOCKSTEP_ACK, self._on_ack, LOCKSTEP_QOS)
            self.playback_clock = PlaybackClock(rate, self.bag_start_ns, paused=start_paused)
            self.published_count = 0
            self.loops_done = 0
            self.finished = threading.Event()
            self.error: str | None = None
            self._stop = threading.Event()
            log = self.get_logger()  # one call site per filter: rclpy refuses another throttle at the same line
            self.barrier = LockstepBarrier(
                self.acks, self._stop, self.lockstep_nudge_s, lambda: self.playback_clock.paused,
                lambda: {info.node_name for info in self.get_publishers_info_by_topic(LOCKSTEP_ACK)},
                warn_missing=lambda text: log.warning(text),
                warn_lagging=lambda text: log.warning(text, throttle_duration_sec=10.0))
            for name, handler in (("pause", self._pause), ("resume", self._resume),
                                  ("toggle_paused", self._toggle)):
                self.create_service(Trigger, f"~/{name}", handler)
            self.create_service(SetBool, "~/set_paused", self._set_paused)
            self.get_logger().info(f"playing {len(self._topic_publishers)} topics from {path} "
                                   f"{'in lockstep on simulated time' if self.lockstep else f'at rate {rate}'}"
                                   f"{' (paused: call ~/resume or press space)' if start_paused else ''}")
            self._thread = threading.Thread(target=self._play_lockstep if self.lockstep else self._play,
                                            name="bag_player", daemon=True)
            self._thread.start()
        except (ParameterException, NameValidationException) as error:  # e.g. a wrong type
            raise InputError(f"{self.get_name()}: {error}") from None

    # ------------------------------------------------------------------ pause control

    def _pause(self, request, response):
        response.success = self.playback_clock.pause()
        response.message = "paused" if response.success else "already paused"
        return response

    def _resume(self, request, response):
        response.success = self.playback_clock.resume()
        response.message = "resumed" if response.success else "was not paused"
        return response

    def _toggle(self, request, response):
        response.success = True
        response.message = "paused" if self.playback_clock.toggle() else "resumed"
        return response

    def _set_paused(self, request, response):
        changed = self.playback_clock.pause() if request.data else self.playback_clock.resume()
        response.success = True
        response.message = ("paused" if request.data else "resumed") + ("" if changed else " (no change)")
        return response

    def toggle_paused(self) -> bool:
        paused = self.playback_clock.toggle()
        self.get_logger().info("paused" if paused else "resumed")
        return paused

    # ------------------------------------------------------------------ playback thread

    def _publish_clock(self) -> None:
        if self.clock_publisher is not None:
            message = Clock()
            now_ns = self.playback_clock.now_ns()
            message.clock.sec, message.clock.nanosec = divmod(now_ns, 1_000_000_000)
            self.clock_publisher.publish(message)

    def _wait_until(self, bag_time_ns: int) -> bool:
        """Sleep until ``bag_time_ns`` is due, publishing /clock meanwhile; False if stopped."""
        while not self._stop.is_set():
            self.playback_clock.changed.clear()
            remaining_ns = self.playback_clock.wall_until_ns(bag_time_ns)
            if remaining_ns is not None and remaining_ns <= 0:
                return True
            sleep_ns = MAX_SLEEP_S * 1e9 if remaining_ns is None else min(remaining_ns, MAX_SLEEP_S * 1e9)
            if self._clock_ticker is not None:
                due_ns = self._clock_ticker.until_ns(self._monotonic_ns())
                if due_ns <= 0:
                    self._publish_clock()
                    self._clock_ticker.ticked(self._monotonic_ns())
                    continue
                sleep_ns = min(sleep_ns, due_ns)
            self.playback_clock.changed.wait(sleep_ns / 1e9)
        return False

    @staticmethod
    def _monotonic_ns() -> int:
        return time.monotonic_ns()

    def _play(self) -> None:
        self._clock_ticker = ClockTicker(int(1e9 / self.clock_hz), self._monotonic_ns()) if self.clock_hz > 0 else None
        if self.delay_s > 0.0 and self._stop.wait(self.delay_s):
            self.finished.set()
            return
        try:
            while not self._stop.is_set():
                messages = self.reader.ordered_messages(list(self._topic_publishers), start_ns=self.bag_start_ns)
                first = next(messages, None)  # the read-ahead happens before the clock starts
                self.playback_clock.reset(self.bag_start_ns)
                for message in itertools.chain([first] if first is not None else [], messages):
                    if not self._wait_until(message.log_time_ns):
                        return
                    self._topic_publishers[message.topic].publish(message.data)
                    self.published_count += 1
                self.loops_done += 1
                if not self.loop:
                    break
        except Exception as error:  # noqa: BLE001 - reported, never a silent thread death
            self.error = f"playback stopped: {error}"
            self.get_logger().error(self.error)
        finally:
            for problem in self.reader.problems:
                self.get_logger().debug(problem)
            self.finished.set()
            if self.on_finished is not None and not self._stop.is_set():
                self.on_finished()

    # ------------------------------------------------------------------ lockstep (simulated time)

    def _on_ack(self, message: LockstepAck) -> None:
        self.acks.record(Acknowledgement(message.node, message.topic, time_to_ns(message.stamp),
                                         time_to_ns(message.part_states_stamp)))

    def hold_inputs(self, duration_s: float) -> None:
        """Lockstep: let the clock run ``duration_s`` on while the recorded messages wait (a tracker and
        glove silent that long); every later message comes that much later on the clock."""
        self.schedule.hold_inputs(int(round(duration_s * 1e9)))

    def _advance_clock(self, clock_ns: int) -> bool:
        self.clock_ns = clock_ns
        message = Clock()
        message.clock.sec, message.clock.nanosec = divmod(clock_ns, 1_000_000_000)
        publisher = self.clock_publisher
        assert publisher is not None  # made whenever lockstep is on
        publish = lambda: publisher.publish(message)  # noqa: E731
        publish()
        return self.barrier.wait(publisher.topic_name, clock_ns, publish, part_states_topic=PART_STATES)

    def _publish_lockstep(self, message) -> bool:
        publisher = self._topic_publishers[message.topic]
        publish = lambda: publisher.publish(message.data)  # noqa: E731
        publish()
        self.published_count += 1
        if not self.acks.nodes(publisher.topic_name):
            return True
        stamp = getattr(deserialize_message(message.data, self._types[message.topic]), "header", None)
        return self.barrier.wait(publisher.topic_name, 0 if stamp is None else time_to_ns(stamp.stamp), publish)

    def _play_lockstep(self) -> None:
        """Play the recording on simulated time, in steps acknowledged by the graph (see the class docstring)."""
        if (self.delay_s > 0.0 and self._stop.wait(self.delay_s)) or not self.barrier.wait_for_nodes(self.lockstep_nodes):
            self.finished.set()
            return
        while self.playback_clock.paused and not self._stop.is_set():  # nothing, not even the first clock, before
            self.playback_clock.changed.wait(MAX_SLEEP_S)
            self.playback_clock.changed.clear()
        schedule = self.schedule
        try:
            while not self._stop.is_set():
                if not self._advance_clock(schedule.start_pass()):
                    return
                for message in self.reader.ordered_messages(list(self._topic_publishers), start_ns=self.bag_start_ns):
                    gap_ns = schedule.skip_gap(message.log_time_ns)
                    if gap_ns is not None:
                        self.get_logger().warning(f"lockstep: skipping a {1e-9 * gap_ns:.1f} s gap before "
                                                  f"{message.topic} (more than lockstep_max_gap_s)")
                    while (clock_ns := schedule.next_clock_ns(message.log_time_ns)) is not None:
                        if not self._advance_clock(clock_ns):
                            return
                    if not self._publish_lockstep(message):
                        return
                self.loops_done += 1
                if not self.loop:
                    break
                schedule.next_pass()
            if self._stop.is_set():
                return
            for clock_ns in schedule.tail(self.lockstep_tail_ns):
                if not self._advance_clock(clock_ns):
                    return
        except Exception as error:  # noqa: BLE001 - reported, never a silent thread death
            self.error = f"playback stopped: {error}"
            self.get_logger().error(self.error)
        finally:
            self.finished.set()
            if self.on_finished is not None and not self._stop.is_set():
                self.on_finished()

    def stop(self) -> None:
        self._stop.set()
        self.playback_clock.changed.set()
        self.acks.wake()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def destroy_node(self) -> None:
        self.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    import rclpy

    from virdas_ros.bag.keyboard import keyboard_toggle

    def make_player() -> BagPlayer:
        player = BagPlayer(on_finished=lambda: rclpy.try_shutdown())
        keyboard_toggle(player.toggle_paused)
        return player

    return run_node(make_player, args)


if __name__ == "__main__":
    sys.exit(main())
