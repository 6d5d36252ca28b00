"""Inspect a running graph: list topics, show their info, echo messages, measure rates."""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections import deque

from virdas_ros.ros.dds_profile import use_graph_dds_profile

DISCOVERY_WAIT_S = 1.5


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "topic",
        help="inspect a running graph (list, info, echo, hz), like `ros2 topic`",
        description="Inspect the topics of a running graph. Honours ROS_DOMAIN_ID and "
        "ROS_AUTOMATIC_DISCOVERY_RANGE like any ROS 2 process.",
    )
    verbs = parser.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True

    list_parser = verbs.add_parser("list", help="list the topics that exist in the graph")
    list_parser.add_argument("-t", "--show-types", action="store_true", help="print each topic's type")
    list_parser.add_argument("--spin-time", type=float, default=DISCOVERY_WAIT_S, metavar="S",
                             help=f"seconds to wait for discovery (default {DISCOVERY_WAIT_S})")
    list_parser.set_defaults(func=run_list)

    info_parser = verbs.add_parser("info", help="type, publishers and subscribers of a topic")
    info_parser.add_argument("topic")
    info_parser.add_argument("-v", "--verbose", action="store_true", help="list nodes and QoS")
    info_parser.add_argument("--spin-time", type=float, default=DISCOVERY_WAIT_S, metavar="S")
    info_parser.set_defaults(func=run_info)

    echo_parser = verbs.add_parser("echo", help="print the messages of a topic as YAML")
    echo_parser.add_argument("topic")
    echo_parser.add_argument("--once", action="store_true", help="print one message and exit")
    echo_parser.add_argument("-n", "--count", "--times", type=int, default=0, metavar="N",
                             help="exit after N messages (0: never)")
    echo_parser.add_argument("--wait-timeout", type=float, default=None, metavar="S",
                             help="exit with status 1 if the topic has no publisher after S seconds "
                             "(default: wait until interrupted)")
    echo_parser.add_argument("--no-wait", action="store_true",
                             help="exit with status 1 at once if the topic has no publisher")
    echo_parser.set_defaults(func=run_echo)

    hz_parser = verbs.add_parser("hz", help="receive rate of a topic with min, max and std dev")
    hz_parser.add_argument("topic")
    hz_parser.add_argument("-w", "--window", type=int, default=10000, metavar="N",
                           help="number of intervals the statistics use (default 10000)")
    hz_parser.add_argument("--duration", type=float, default=None, metavar="S",
                           help="stop after S seconds (default: until interrupted)")
    hz_parser.add_argument("--wait-timeout", type=float, default=None, metavar="S",
                           help="exit with status 1 if the topic has no publisher after S seconds")
    hz_parser.set_defaults(func=run_hz)


class _Session:
    """One rclpy context and node for the command's lifetime."""

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        use_graph_dds_profile()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, duration_s: float) -> None:
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline and self.context.ok():
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))

    def topics(self) -> dict[str, list[str]]:
        return dict(self.node.get_topic_names_and_types())

    def wait_for_topic(self, topic: str, timeout_s: float | None) -> list[str] | None:
        """Spin until the topic has a publisher; its types, or None at the deadline."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self.context.ok():
            if self.node.get_publishers_info_by_topic(topic):
                return self.topics().get(topic)
            if deadline is not None and time.monotonic() >= deadline:
                return None
            self.executor.spin_once(timeout_sec=0.05)
        return None

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _normalised(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic


def run_list(args: argparse.Namespace) -> int:
    session = _Session("virdas_topic_list")
    try:
        session.spin_for(args.spin_time)
        for topic, types in sorted(session.topics().items()):
            print(f"{topic} [{', '.join(types)}]" if args.show_types else topic)
    finally:
        session.close()
    return 0


def run_info(args: argparse.Namespace) -> int:
    topic = _normalised(args.topic)
    session = _Session("virdas_topic_info")
    try:
        session.spin_for(args.spin_time)
        types = session.topics().get(topic)
        if types is None:
            print(f"virdas topic info: unknown topic {topic!r}", file=sys.stderr)
            return 1
        publishers = session.node.get_publishers_info_by_topic(topic)
        subscribers = session.node.get_subscriptions_info_by_topic(topic)
        print(f"Type: {', '.join(types)}")
        print(f"Publisher count: {len(publishers)}")
        if args.verbose:
            _print_endpoints(publishers)
        print(f"Subscription count: {len(subscribers)}")
        if args.verbose:
            _print_endpoints(subscribers)
    finally:
        session.close()
    return 0


def _print_endpoints(endpoints) -> None:
    for endpoint in endpoints:
        qos = endpoint.qos_profile
        print(f"  Node: {endpoint.node_namespace.rstrip('/')}/{endpoint.node_name}")
        print(f"    Reliability: {qos.reliability.name}  Durability: {qos.durability.name}  "
              f"History depth: {qos.depth}")


def _subscription_qos(session: _Session, topic: str):
    """A QoS that matches every publisher (latched topics need transient local)."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    publishers = session.node.get_publishers_info_by_topic(topic)
    qos = QoSProfile(depth=100)
    if publishers and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in publishers):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return qos


def _resolve_type(types: list[str]):
    """The message class of a topic; InputError (one line, exit 2) if it is not installed."""
    from virdas_ros.ros.messages import message_type_from_name

    return message_type_from_name(types[0])


def _wait_or_explain(session: _Session, topic: str, args, verb: str) -> list[str] | None:
    """Spin until the topic has a publisher; its types, or None after saying why."""
    if getattr(args, "no_wait", False):
        timeout_s: float | None = DISCOVERY_WAIT_S  # discovery itself takes a moment
    elif args.wait_timeout is not None:
        timeout_s = max(0.0, args.wait_timeout)
    else:
        timeout_s = None
    types = session.wait_for_topic(topic, DISCOVERY_WAIT_S if timeout_s is None else timeout_s)
    if types is None and timeout_s is None and session.context.ok():
        print(f"virdas topic {verb}: topic {topic!r} has no publisher yet; waiting (Ctrl-C to stop)",
              file=sys.stderr, flush=True)
        types = session.wait_for_topic(topic, None)
    if types is None and session.context.ok():
        print(f"virdas topic {verb}: topic {topic!r} has no publisher", file=sys.stderr)
    return types


def _subscribe(session: _Session, topic: str, args, verb: str, callback) -> bool:
    """Wait for the topic's publisher, then subscribe ``callback`` with its message type and a QoS that
    matches it; False (after saying why) when no publisher came."""
    types = _wait_or_explain(session, topic, args, verb)
    if types is None:
        return False
    session.node.create_subscription(_resolve_type(types), topic, callback, _subscription_qos(session, topic))
    return True


def run_echo(args: argparse.Namespace) -> int:
    from virdas_ros.ros.messages import message_to_yaml

    topic = _normalised(args.topic)
    limit = 1 if args.once else args.count
    session = _Session("virdas_topic_echo")
    try:
        printed = 0

        def on_message(message) -> None:
            nonlocal printed
            if limit and printed >= limit:
                return
            print(message_to_yaml(message))
            print("---", flush=True)
            printed += 1

        if not _subscribe(session, topic, args, "echo", on_message):
            return 1
        while session.context.ok() and not (limit and printed >= limit):
            session.executor.spin_once(timeout_sec=0.1)
    finally:
        session.close()
    return 0


def rate_statistics(receive_times_s: list[float]) -> dict[str, float] | None:
    """Rate and interval statistics of receive times (seconds, increasing)."""
    if len(receive_times_s) < 2:
        return None
    intervals_s = [b - a for a, b in zip(receive_times_s, receive_times_s[1:])]
    mean_s = statistics.fmean(intervals_s)
    return {
        "rate_hz": 1.0 / mean_s if mean_s > 0 else math.inf,
        "min_s": min(intervals_s),
        "max_s": max(intervals_s),
        "std_dev_s": statistics.pstdev(intervals_s),
        "window": len(intervals_s),
    }


def run_hz(args: argparse.Namespace) -> int:
    topic = _normalised(args.topic)
    session = _Session("virdas_topic_hz")
    try:
        receive_times_s: deque[float] = deque(maxlen=args.window + 1)
        if not _subscribe(session, topic, args, "hz", lambda _m: receive_times_s.append(time.monotonic())):
            return 1
        started = time.monotonic()
        next_report = started + 1.0
        while session.context.ok():
            session.executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if now >= next_report:
                next_report += 1.0
                stats = rate_statistics(list(receive_times_s))
                if stats is None:
                    print("no new messages", flush=True)
                else:
                    print(f"average rate: {stats['rate_hz']:.3f}\n"
                          f"\tmin: {stats['min_s']:.6f}s max: {stats['max_s']:.6f}s "
                          f"std dev: {stats['std_dev_s']:.6f}s window: {stats['window']}", flush=True)
            if args.duration is not None and now - started >= args.duration:
                break
    finally:
        session.close()
    return 0
