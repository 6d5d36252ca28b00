"""Graph latency: a hand pose entering at 1 kHz to the hand wrench and the part state leaving, composed and one process per node.

Usage (the whole benchmark, about 5 minutes)::

    .venv/bin/python bench/graph_latency.py [--duration 60] [--rates 100,1000] [--modes composed,separate]
    .venv/bin/python bench/graph_latency.py --transports loopback,shm   # the two one-host transports, same run

``--transports`` (default ``loopback``): the DDS transport of every process, the probe's included
(``virdas_ros.ros.dds_profile.transport_environment``): ``loopback`` is the graph's one-host
profile (UDP on 127.0.0.1, no shared memory), ``shm`` the graph's timing with rmw_fastrtps's
LOCALHOST transports (shared memory and UDP). With more than one, each runs in its own
invocation of this script one after the other (Fast DDS reads its profile once per process),
and one report holds them all.

It writes ``bench/graph_latency.md`` (tables), ``bench/graph_latency.json`` (every figure) and
``bench/graph_latency_cdf.png``. For each graph layout (``composed``: constraint manager,
stiffness controller and physics on one executor in one process, as ``virdas run`` builds them;
``separate``: one process per node, as ``virdas_ros.session.launch`` starts them) and each physics
``publish_rate_hz``:

- a driver process publishes ``/hand/pose`` at 1 kHz, each pose stamped with the wall clock
  (``time.time_ns()``, CLOCK_REALTIME, shared by every process on the host) just before publishing;
- this process grasps the peg (``/glove/grasp`` grasping=true) and, once the wrenches name the peg,
  measures for ``--duration`` seconds;
- (a) pose -> ``/hand/wrench`` with the same stamp, received here (exact match by stamp);
- (b) pose -> the first ``/parts/states`` the physics published after it received that pose's spring (or wrench),
  received here. The physics and the stiffness controller run as their own classes with a thin
  recording layer (receive times of wrenches, publish times of states, counts), written at exit;
  their behaviour is unchanged.

Internal: ``--child NODE`` runs one instrumented node (or the composed graph, or the driver) and
is what the benchmark starts; it is not meant to be called by hand.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from virdas_ros.report.tables import markdown_table

REPOSITORY = Path(__file__).resolve().parents[1]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
OUT_DIR = REPOSITORY / "bench"
RECORD_DIR_ENV = "VIRDAS_LATENCY_RECORD_DIR"
POSE_RATE_HZ = 1000.0
PEG_COM_M = np.array([0.05, 0.0, 0.015])   # the peg's centre of mass at rest (scenes/peg_in_hole.yaml)
HAND_LIFT_M = 0.002                        # the hand holds the peg this high, swaying 1 mm vertically
HAND_SWAY_M = 0.001
HAND_SWAY_HZ = 0.5
# End-to-end (b) p99 targets [ms] by (layout, hand pose rate [Hz]): a graph that keeps time (no queue; one
# process per node within 5 ms at 100 Hz and 10 ms at 1 kHz, composed within 10 ms at 100 Hz), and the
# stretch targets at 1 kHz input (2 ms across processes, 1 ms composed).
TARGET_P99_MS = {("separate", 100.0): 5.0, ("separate", 1000.0): 10.0, ("composed", 100.0): 10.0}
STRETCH_P99_MS = {("separate", 1000.0): 2.0, ("composed", 1000.0): 1.0}
HOP_TOPIC = "/latency_probe/hop"  # the bare hop's topic (bare_hop), private to the benchmark
HOP_RATE_HZ, HOP_SECONDS = 100.0, 12.0


def _target(r: dict, table: dict) -> float | None:
    """The case's target; none for a baseline (the spring moved only by the controller's springs)."""
    if r.get("follow_hand_pose") is False:
        return None
    return table.get((r["layout"], float(r["pose_rate_hz_nominal"])))


def _verdict(p99_ms: float, target: float | None) -> str:
    if target is None:
        return "-"
    return "yes" if p99_ms <= target else f"**no** (+{p99_ms - target:.1f} ms)"
CDF_PERCENTS = sorted(set(np.linspace(0.0, 100.0, 201).tolist()) | {99.5, 99.9})  # the CDF kept in the JSON


def cdf_points(latencies_ns) -> list[float]:
    """The latency [ms] at each of CDF_PERCENTS; empty for no samples."""
    values_ms = np.asarray(latencies_ns, dtype=float).ravel() * 1e-6
    return np.percentile(values_ms, CDF_PERCENTS).tolist() if values_ms.size else []


# --- pure helpers (tested in test/bench/test_graph_latency_helpers.py) ------------------------

def stamp_to_ns(sec: int, nanosec: int) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return int(sec) * 1_000_000_000 + int(nanosec)


def ns_to_stamp(time_ns: int) -> tuple[int, int]:
    """Integer nanoseconds as (sec, nanosec)."""
    return int(time_ns // 1_000_000_000), int(time_ns % 1_000_000_000)


def latency_table(latencies_ns) -> dict[str, float]:
    """count, p50, p99, max, mean [ms] of latencies [ns]; NaN figures for an empty input."""
    values_ms = np.asarray(latencies_ns, dtype=float).ravel() * 1e-6
    if values_ms.size == 0:
        return {"count": 0, "p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan, "mean_ms": math.nan}
    if not np.all(np.isfinite(values_ms)):
        raise ValueError(f"latencies must be finite, got {int(np.sum(~np.isfinite(values_ms)))} non-finite value(s)")
    return {"count": int(values_ms.size), "p50_ms": float(np.percentile(values_ms, 50)),
            "p99_ms": float(np.percentile(values_ms, 99)), "max_ms": float(values_ms.max()),
            "mean_ms": float(values_ms.mean())}


@dataclass(frozen=True)
class StampMatch:
    """Latencies of the received messages whose stamp was sent, and what was lost or unexpected."""

    latencies_ns: np.ndarray   # (matched,) receive time minus send time [ns], in send order
    sent_stamps_ns: np.ndarray  # (matched,) the stamps that were matched
    missing: int               # sent, never received
    unexpected: int            # received, never sent (or outside the window)
    duplicates: int            # received more than once (the first counts)


def match_by_stamp(sent_ns, received) -> StampMatch:
    """Match received messages to sent ones by exact stamp.

    ``sent_ns``: (n,) stamps [ns], each also its send time. ``received``: (m, 2) rows of
    (stamp [ns], receive time [ns]). The first receipt of a stamp counts.
    """
    sent = np.asarray(sent_ns, dtype=np.int64).ravel()
    rows = np.asarray(received, dtype=np.int64).reshape(-1, 2)
    if np.unique(sent).size != sent.size:
        raise ValueError("sent stamps must be distinct: the match is by stamp")
    stamps, first = np.unique(rows[:, 0], return_index=True)
    duplicates = int(rows.shape[0] - stamps.size)
    receive_ns = rows[first, 1]
    found = np.isin(sent, stamps)
    matched = sent[found]
    index = np.searchsorted(stamps, matched)
    return StampMatch(latencies_ns=receive_ns[index] - matched, sent_stamps_ns=matched,
                      missing=int(sent.size - matched.size), unexpected=int(stamps.size - np.isin(stamps, sent).sum()),
                      duplicates=duplicates)


def first_at_or_after(event_ns, times_ns) -> np.ndarray:
    """Index into sorted ``times_ns`` of the first time >= each event [ns]; len(times_ns) when none."""
    times = np.asarray(times_ns, dtype=np.int64).ravel()
    if times.size > 1 and np.any(np.diff(times) < 0):
        raise ValueError("times_ns must be sorted (publish order)")
    return np.searchsorted(times, np.asarray(event_ns, dtype=np.int64), side="left")


def loss_counts(sent: int, received: int) -> dict[str, float]:
    """Sent, received, lost and the lost fraction [%] of one hop."""
    lost = int(sent) - int(received)
    return {"sent": int(sent), "received": int(received), "lost": lost,
            "lost_percent": 100.0 * lost / sent if sent else math.nan}


def in_window(stamps_ns, start_ns: int, end_ns: int) -> np.ndarray:
    """Boolean mask of stamps in [start, end)."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    return (stamps >= start_ns) & (stamps < end_ns)




# --- instrumented nodes (run in the children) ---------------------------------------------

class _RecordingPublisher:
    """A publisher that records (stamp [ns], publish time [ns]) before each publish."""

    def __init__(self, publisher, rows: list[tuple[int, int]]) -> None:
        self._publisher, self._rows = publisher, rows

    def publish(self, message) -> None:
        from virdas_ros.ros.cdr import header_stamp

        stamp_ns = stamp_to_ns(*header_stamp(message)) if isinstance(message, bytes) else stamp_to_ns(
            message.header.stamp.sec, message.header.stamp.nanosec)
        self._rows.append((stamp_ns, time.time_ns()))
        self._publisher.publish(message)

    def __getattr__(self, name):
        return getattr(self._publisher, name)


def _record_path(name: str) -> Path | None:
    directory = os.environ.get(RECORD_DIR_ENV)
    return Path(directory) / f"{name}.npz" if directory else None


def _instrumented_classes():
    from virdas_ros.nodes.physics import PhysicsNode
    from virdas_ros.ros.cdr import header_stamp
    from virdas_ros.nodes.stiffness_controller import StiffnessControllerNode

    class RecordingPhysics(PhysicsNode):
        """The physics node, recording when each wrench arrives and when each state array leaves."""

        def __init__(self, *args, **kwargs) -> None:
            self.wrench_rows: list[tuple[int, int]] = []
            self.spring_rows: list[tuple[int, int]] = []
            self.pose_moved_rows: list[tuple[int, int]] = []  # hand poses that moved the held spring on
            self.state_rows: list[tuple[int, int]] = []
            # (start [ns, wall], duration [ns], steps, 1 for an answer to new hand input / 0 for a tick) of each
            # wall-time tick and of each answer that stepped
            self.tick_rows: list[tuple[int, int, int, int]] = []
            super().__init__(*args, **kwargs)
            self.state_publisher = _RecordingPublisher(self.state_publisher, self.state_rows)

        def handle_wrench(self, message) -> None:  # every wrench taken, also those taken in a burst
            stamp = message.header.stamp
            self.wrench_rows.append((stamp_to_ns(stamp.sec, stamp.nanosec), time.time_ns()))
            super().handle_wrench(message)

        def on_spring_data(self, data: bytes) -> None:  # the hand's input when the spring is evaluated here
            self.spring_rows.append((stamp_to_ns(*header_stamp(data)), time.time_ns()))
            super().on_spring_data(data)

        def on_hand_pose_data(self, data: bytes) -> None:  # the hand's input when it moves the held spring on
            received_ns, acted_ns = time.time_ns(), self.hand.acted_pose_ns
            super().on_hand_pose_data(data)
            if self.hand.acted_pose_ns != acted_ns:
                self.pose_moved_rows.append((stamp_to_ns(*header_stamp(data)), received_ns))

        def _timed(self, stepping, answer: bool) -> None:
            wall_ns, started_ns, steps_before = time.time_ns(), time.perf_counter_ns(), self.steps_done
            stepping()
            if not answer or self.steps_done > steps_before:
                self.tick_rows.append((wall_ns, time.perf_counter_ns() - started_ns, self.steps_done - steps_before,
                                       int(answer)))

        def on_tick(self) -> None:
            self._timed(super().on_tick, answer=False)

        def step_for_new_spring(self) -> None:  # a step taken as a spring arrives counts as a tick's
            self._timed(super().step_for_new_spring, answer=True)

        def destroy_node(self) -> None:
            path = _record_path("physics")
            if path is not None:
                np.savez(path, wrench=np.array(self.wrench_rows, dtype=np.int64).reshape(-1, 2),
                         spring=np.array(self.spring_rows, dtype=np.int64).reshape(-1, 2),
                         pose_moved=np.array(self.pose_moved_rows, dtype=np.int64).reshape(-1, 2),
                         state=np.array(self.state_rows, dtype=np.int64).reshape(-1, 2),
                         tick=np.array(self.tick_rows, dtype=np.int64).reshape(-1, 4),
                         steps_behind=self.steps_behind)
            super().destroy_node()

    class RecordingStiffness(StiffnessControllerNode):
        """The stiffness controller, recording each hand pose it gets and each wrench it publishes."""

        def __init__(self, *args, **kwargs) -> None:
            self.pose_rows: list[tuple[int, int]] = []
            self.pose_cost_ns: list[int] = []  # time spent in each hand-pose callback [ns]
            self.published_rows: list[tuple[int, int]] = []
            self.spring_published_rows: list[tuple[int, int]] = []
            super().__init__(*args, **kwargs)
            self.wrench_publisher = _RecordingPublisher(self.wrench_publisher, self.published_rows)
            self.out.spring_publisher = _RecordingPublisher(self.out.spring_publisher, self.spring_published_rows)

        def _on_hand_pose(self, message) -> None:  # one callback: the poses waiting are taken too
            started_ns = time.perf_counter_ns()
            super()._on_hand_pose(message)
            self.pose_cost_ns.append(time.perf_counter_ns() - started_ns)

        def _hand_pose(self, message, newest: bool) -> None:  # every pose taken
            stamp = message.header.stamp
            self.pose_rows.append((stamp_to_ns(stamp.sec, stamp.nanosec), time.time_ns()))
            super()._hand_pose(message, newest)

        def destroy_node(self) -> None:
            path = _record_path("stiffness_controller")
            if path is not None:
                np.savez(path, pose=np.array(self.pose_rows, dtype=np.int64).reshape(-1, 2),
                         pose_cost=np.array(self.pose_cost_ns, dtype=np.int64),
                         wrench=np.array(self.published_rows, dtype=np.int64).reshape(-1, 2),
                         spring=np.array(self.spring_published_rows, dtype=np.int64).reshape(-1, 2))
            super().destroy_node()

    return RecordingPhysics, RecordingStiffness


def _patch_node_modules() -> None:
    """Make the graph builders use the recording classes (same behaviour, plus timestamps)."""
    import virdas_ros.nodes.physics as physics_module
    import virdas_ros.nodes.stiffness_controller as stiffness_module

    physics_module.PhysicsNode, stiffness_module.StiffnessControllerNode = _instrumented_classes()


def _child_context():
    """A child's rclpy context and its stop flag (a list, non-empty once SIGINT or SIGTERM came): own handlers,
    since rclpy's SIGINT handling did not always end the spin loop in time."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    stop: list[bool] = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    return context, stop


def _child_composed(args: list[str]) -> int:
    """The graph of ComposedGraph without its drivers (the benchmark's driver feeds it), until SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from virdas_ros.session.graph import ComposedGraph, GraphOptions

    parser = argparse.ArgumentParser()
    parser.add_argument("--publish-rate", type=float, required=True)
    parser.add_argument("--experience-table", required=True)
    parser.add_argument("--physics-parameters", default="{}", help="more physics parameters (JSON)")
    options = parser.parse_args(args)
    _patch_node_modules()
    context, stop = _child_context()
    graph = ComposedGraph(GraphOptions(scene=SCENE, duration_s=1e9, experience_table=Path(options.experience_table),
                                       extra_parameters={"physics": {"publish_rate_hz": options.publish_rate,
                                                                     **json.loads(options.physics_parameters)}}),
                          context)
    for name in ("tracker_driver", "glove_driver"):  # the benchmark's driver process replaces them
        node = graph.nodes.pop(name)
        graph.executor.remove_node(node)
        node.destroy_node()
    try:
        while not stop and context.ok():
            graph.executor.spin_once(timeout_sec=0.01)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        graph.close()
        rclpy.try_shutdown(context=context)
    return 0


def _child_driver(args: list[str]) -> int:
    """Publish /hand/pose at 1 kHz, stamped with time.time_ns() just before publishing, until SIGINT."""
    import rclpy
    from geometry_msgs.msg import PoseStamped

    from virdas_ros.ros.topics import HAND_POSE, SCENE_FRAME, STREAM_QOS

    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--rate", type=float, default=POSE_RATE_HZ)
    options = parser.parse_args(args)
    context, stop = _child_context()
    node = rclpy.create_node("latency_driver", context=context)
    publisher = node.create_publisher(PoseStamped, HAND_POSE, STREAM_QOS)
    message = PoseStamped()
    message.header.frame_id = SCENE_FRAME
    message.pose.orientation.w = 1.0
    period_ns = int(1e9 / options.rate)
    stamps: list[int] = []
    start_ns = next_ns = time.monotonic_ns()
    last_stamp = 0
    late = 0
    while not stop:
        wait_ns = next_ns - time.monotonic_ns()
        if wait_ns > 0:
            time.sleep(wait_ns * 1e-9)
        elif wait_ns < -period_ns:
            late += 1
        t_s = (next_ns - start_ns) * 1e-9
        message.pose.position.x, message.pose.position.y = float(PEG_COM_M[0]), float(PEG_COM_M[1])
        message.pose.position.z = float(PEG_COM_M[2] + HAND_LIFT_M + HAND_SWAY_M * math.sin(2 * math.pi * HAND_SWAY_HZ * t_s))
        stamp_ns = max(time.time_ns(), last_stamp + 1)  # distinct stamps, the send time to 1 ns
        message.header.stamp.sec, message.header.stamp.nanosec = ns_to_stamp(stamp_ns)
        publisher.publish(message)
        stamps.append(stamp_ns)
        last_stamp = stamp_ns
        next_ns += period_ns
    np.savez(options.out, stamps=np.array(stamps, dtype=np.int64), late=late)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return 0


def _child_hop_reader(args: list[str]) -> int:
    """Receive ``HOP_TOPIC`` on a node process's executor and record stamp -> callback [ns] of each message, until SIGINT."""
    import rclpy
    from geometry_msgs.msg import PoseStamped

    from virdas_ros.ros.executors import NODE_PROCESS_EXECUTOR, make_executor
    from virdas_ros.ros.topics import STREAM_QOS

    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    options = parser.parse_args(args)
    context, stop = _child_context()
    node = rclpy.create_node("latency_hop_reader", context=context)
    latencies_ns: list[int] = []
    node.create_subscription(PoseStamped, HOP_TOPIC, lambda m: latencies_ns.append(
        time.time_ns() - stamp_to_ns(m.header.stamp.sec, m.header.stamp.nanosec)), STREAM_QOS)
    executor = make_executor(context, NODE_PROCESS_EXECUTOR)
    executor.add_node(node)
    while not stop:
        executor.spin_once(timeout_sec=0.05)
    np.savez(options.out, latencies_ns=np.array(latencies_ns, dtype=np.int64))
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return 0


def _child_node(name: str, args: list[str]) -> int:
    from virdas_ros.ros.node_main import run_node

    physics_class, stiffness_class = _instrumented_classes()
    node_class = {"physics": physics_class, "stiffness_controller": stiffness_class}[name]
    return run_node(lambda: node_class(), [sys.argv[0], *args])


# --- the benchmark (parent) ---------------------------------------------------------------

def _python() -> str:
    return sys.executable


class Probe:
    """This process's node: grasps, receives wrenches and part states with their receive times."""

    def __init__(self, context) -> None:
        from rclpy.executors import SingleThreadedExecutor

        from virdas_msgs.msg import GraspState, HandWrench, PartStateArray
        from virdas_ros.ros.subscriptions import PolledStreams
        from virdas_ros.ros.topics import GLOVE_GRASP, HAND_WRENCH, PART_STATES, STREAM_QOS

        import rclpy

        self.node = rclpy.create_node("latency_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.wrenches: list[tuple[int, int]] = []
        self.states: list[tuple[int, int]] = []
        self.held = ""
        self.grasp_type = GraspState
        self.grasp_publisher = self.node.create_publisher(GraspState, GLOVE_GRASP, STREAM_QOS)
        self.node.create_subscription(HandWrench, HAND_WRENCH, self._on_wrench, STREAM_QOS)
        # Polled, not spun (1 kHz of executor wake-ups would take a third of a core), raw (the probe needs only
        # each array's stamp, read from the bytes), each with its DDS receive time.
        self._streams = PolledStreams(self.node)
        self._states = self._streams.subscribe(PartStateArray, PART_STATES, raw=True, qos=STREAM_QOS)

    def _on_wrench(self, message) -> None:
        now_ns = time.time_ns()
        self.wrenches.append((stamp_to_ns(message.header.stamp.sec, message.header.stamp.nanosec), now_ns))
        self.held = message.part

    def _take_states(self) -> None:
        from virdas_ros.ros.cdr import header_stamp
        from virdas_ros.ros.subscriptions import take_waiting_received

        for data, received_ns in take_waiting_received(self._states, 10_000):
            self.states.append((stamp_to_ns(*header_stamp(data)), received_ns))

    def grasp(self, grasping: bool) -> None:
        message = self.grasp_type(grasping=grasping, flexion_rad=1.0 if grasping else 0.0)
        message.header.stamp.sec, message.header.stamp.nanosec = ns_to_stamp(time.time_ns())
        self.grasp_publisher.publish(message)

    def spin_for(self, duration_s: float) -> None:
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
            self._take_states()

    def spin_until(self, condition, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
            self._take_states()
        return condition()


def _cpu_s(process) -> float:
    times = process.cpu_times()
    return times.user + times.system


def host_bare_step_us(blocks: int = 30, steps: int = 10) -> float:
    """The host's speed now: the median bare Bullet step of the mechanism's world [us] (44 on this 2-core
    machine when quiet; twice that in its slow phases, when every figure of a case is slower too)."""
    from virdas_ros.physics.engine import BulletEngine
    from virdas_ros.physics.scene_loader import load_scene

    import pybullet

    engine = BulletEngine(load_scene(REPOSITORY / "scenes" / "mechanism.yaml"))
    try:
        times_s = []
        for _ in range(blocks):
            start = time.perf_counter()
            for _ in range(steps):
                pybullet.stepSimulation(physicsClientId=engine.client)
            times_s.append((time.perf_counter() - start) / steps)
        return float(np.median(times_s)) * 1e6
    finally:
        engine.close()


def bare_hop(probe: Probe, env: dict[str, str], work: Path, seconds: float = HOP_SECONDS) -> dict[str, float]:
    """The floor of one hop of the graph on this host now: a PoseStamped at 100 Hz from this process to an otherwise
    idle process spinning a node process's executor, stamp to callback (as the driver's pose reaches the physics);
    latency_table of it, the first second left out."""
    from geometry_msgs.msg import PoseStamped

    from virdas_ros.ros.topics import STREAM_QOS

    out = work / "bare_hop.npz"
    reader = subprocess.Popen([_python(), str(Path(__file__).resolve()), "--child", "hop_reader", "--out", str(out)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    publisher = probe.node.create_publisher(PoseStamped, HOP_TOPIC, STREAM_QOS)
    try:
        if not probe.spin_until(lambda: publisher.get_subscription_count() > 0, 60.0):
            raise RuntimeError("the bare hop's reader did not subscribe within 60 s")
        probe.spin_for(0.5)  # its reliable reader brought up to date
        message = PoseStamped()
        next_s = time.monotonic()
        end_s = next_s + seconds
        while next_s < end_s:
            next_s += 1.0 / HOP_RATE_HZ
            time.sleep(max(0.0, next_s - time.monotonic()))
            message.header.stamp.sec, message.header.stamp.nanosec = ns_to_stamp(time.time_ns())
            publisher.publish(message)
        probe.spin_for(0.2)
    finally:
        reader.send_signal(signal.SIGINT)
        reader.wait(timeout=30)
        probe.node.destroy_publisher(publisher)
    latencies_ns = np.load(out)["latencies_ns"]
    return latency_table(latencies_ns[int(HOP_RATE_HZ):])


def run_case(layout: str, publish_rate_hz: float, duration_s: float, work: Path, env: dict[str, str],
             probe: Probe, log, pose_rate_hz: float = POSE_RATE_HZ, follow_hand_pose: bool = True,
             extra_physics_parameters: dict | None = None) -> dict:
    """One measurement: start the graph and the driver, grasp, measure ``duration_s``, stop, analyse.
    ``follow_hand_pose`` false: the physics moves the held spring only with the controller's springs (the baseline)."""
    import psutil

    from virdas_ros.session.launch import ros_args

    case = f"{layout}_{int(publish_rate_hz)}hz_poses_{int(pose_rate_hz)}hz" + ("" if follow_hand_pose else "_springs_only")
    physics_parameters = {"follow_hand_pose": follow_hand_pose, **(extra_physics_parameters or {})}
    record_dir = work / case
    record_dir.mkdir(parents=True, exist_ok=True)
    child_env = {**env, RECORD_DIR_ENV: str(record_dir)}
    table = str(record_dir / "experience.json")
    me = str(Path(__file__).resolve())
    commands: dict[str, list[str]] = {}
    if layout == "composed":
        commands["graph"] = [_python(), me, "--child", "composed", "--publish-rate", str(publish_rate_hz),
                             "--experience-table", table, "--physics-parameters", json.dumps(physics_parameters)]
    else:
        scene = str(SCENE)
        commands["constraint_manager"] = [_python(), "-m", "virdas_ros.nodes.constraint_manager",
                                          *ros_args({"scene": scene})]
        commands["stiffness_controller"] = [_python(), me, "--child", "stiffness_controller",
                                            *ros_args({"scene": scene, "experience_table": table})]
        commands["physics"] = [_python(), me, "--child", "physics",
                               *ros_args({"scene": scene, "publish_rate_hz": publish_rate_hz, **physics_parameters})]
    processes: dict[str, subprocess.Popen] = {}
    logs = []
    for name, command in commands.items():
        handle = open(record_dir / f"{name}.log", "w", encoding="utf-8")  # noqa: SIM115 - closed below
        logs.append(handle)
        processes[name] = subprocess.Popen(command, env=child_env, stdout=handle, stderr=subprocess.STDOUT)
    driver_out = record_dir / "driver.npz"
    handle = open(record_dir / "driver.log", "w", encoding="utf-8")  # noqa: SIM115
    logs.append(handle)
    driver = subprocess.Popen([_python(), me, "--child", "driver", "--out", str(driver_out), "--rate", str(pose_rate_hz)],
                              env=child_env,
                              stdout=handle, stderr=subprocess.STDOUT)
    probe.wrenches.clear()
    probe.states.clear()
    probe.held = ""
    result: dict = {"layout": layout, "publish_rate_hz": publish_rate_hz, "pose_rate_hz_nominal": pose_rate_hz,
                    "follow_hand_pose": follow_hand_pose,
                    "duration_s": duration_s, "host_bare_step_us": host_bare_step_us()}  # before the graph starts
    try:
        # 180 s: at a load average of 14 on 2 cores the separate graph did not answer within 60 s.
        if not probe.spin_until(lambda: len(probe.wrenches) > 100 and len(probe.states) > 10, 180.0):
            raise RuntimeError(f"{case}: the graph did not answer within 180 s (logs in {record_dir})")
        for _ in range(10):
            probe.grasp(False)
            probe.spin_for(0.2)
            probe.grasp(True)
            if probe.spin_until(lambda: probe.held == "peg", 2.0):
                break
        else:
            raise RuntimeError(f"{case}: the stiffness controller never grasped the peg")
        probe.spin_for(2.0)  # settle: the spring has lifted the peg, the loop-delay clamp has its estimate
        watched = {name: psutil.Process(p.pid) for name, p in processes.items()}
        watched["driver"] = psutil.Process(driver.pid)
        watched["probe (this process)"] = psutil.Process(os.getpid())
        cpu_start = {name: _cpu_s(p) for name, p in watched.items()}
        psutil.cpu_percent(percpu=True)
        psutil.cpu_times_percent()  # from here: the window's share of steal
        start_ns = time.time_ns()
        log(f"  {case}: measuring {duration_s:g} s")
        probe.spin_for(duration_s)
        end_ns = time.time_ns()
        cpu_end = {name: _cpu_s(p) for name, p in watched.items()}
        machine_percent = psutil.cpu_percent(percpu=True)
        steal_percent = float(getattr(psutil.cpu_times_percent(), "steal", math.nan))
        held_at_end = probe.held
        # Stop the input, then let the graph drain its queues: what never arrives was dropped.
        driver.send_signal(signal.SIGINT)
        count, quiet_since = len(probe.wrenches), time.monotonic()
        deadline = quiet_since + 15.0
        while time.monotonic() < deadline and time.monotonic() - quiet_since < 1.0:
            probe.spin_for(0.1)
            if len(probe.wrenches) != count:
                count, quiet_since = len(probe.wrenches), time.monotonic()
        probe.spin_for(0.3)
    finally:
        for process in [driver, *processes.values()]:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        codes = {}
        for name, process in [("driver", driver), *processes.items()]:
            try:
                codes[name] = process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                codes[name] = process.wait()
        for handle in logs:
            handle.close()
    wall_s = (end_ns - start_ns) * 1e-9
    result["exit_codes"] = codes
    result["held_at_end"] = held_at_end
    result["cpu_percent_of_one_core"] = {name: 100.0 * (cpu_end[name] - cpu_start[name]) / wall_s for name in watched}
    result["machine_cpu_percent_per_core"] = machine_percent
    result["steal_percent"] = steal_percent
    missing = [name for name in ("driver", "physics", "stiffness_controller") if not (record_dir / f"{name}.npz").exists()]
    if missing:
        tails = {p.name: p.read_text(encoding="utf-8")[-1500:] for p in record_dir.glob("*.log")}
        raise RuntimeError(f"{case}: no records from {missing} (exit codes {codes}); log tails: {tails}")
    result.update(analyse(record_dir, np.array(probe.wrenches, dtype=np.int64).reshape(-1, 2),
                          np.array(probe.states, dtype=np.int64).reshape(-1, 2), start_ns, end_ns))
    return result


def analyse(record_dir: Path, probe_wrenches: np.ndarray, probe_states: np.ndarray, start_ns: int, end_ns: int) -> dict:
    """Latencies and losses of one case from the records of the driver, the nodes and the probe."""
    driver = np.load(record_dir / "driver.npz")
    physics = np.load(record_dir / "physics.npz")
    stiffness = np.load(record_dir / "stiffness_controller.npz")
    sent_all = driver["stamps"]
    sent = sent_all[in_window(sent_all, start_ns, end_ns)]
    controller_poses = stiffness["pose"][in_window(stiffness["pose"][:, 0], start_ns, end_ns)]
    published = stiffness["wrench"][in_window(stiffness["wrench"][:, 0], start_ns, end_ns)]
    # What reflects a pose at the physics: the pose itself where it moved the held spring on (follow_hand_pose),
    # else the hand spring it evaluates (the default), else the wrench; the first to arrive counts.
    hand_input = physics["spring"] if "spring" in physics.files and physics["spring"].size else physics["wrench"]
    moved = physics["pose_moved"] if "pose_moved" in physics.files else np.zeros((0, 2), dtype=np.int64)
    hand_input = np.concatenate([hand_input, moved])
    hand_input = hand_input[np.argsort(hand_input[:, 1], kind="stable")]
    moved_first = match_by_stamp(sent, moved[in_window(moved[:, 0], start_ns, end_ns)])
    at_physics = hand_input[in_window(hand_input[:, 0], start_ns, end_ns)]
    at_probe = probe_wrenches[in_window(probe_wrenches[:, 0], start_ns, end_ns)]

    wrench_at_probe = match_by_stamp(sent, at_probe)
    wrench_at_physics = match_by_stamp(sent, at_physics)
    pose_at_controller = match_by_stamp(sent, controller_poses)
    wrench_published = match_by_stamp(sent, published)
    # The controller's spring publishes (the first with each stamp: the early one, if it was sent).
    spring_rows = stiffness["spring"] if "spring" in stiffness.files else np.zeros((0, 2), dtype=np.int64)
    spring_published = match_by_stamp(sent, spring_rows[in_window(spring_rows[:, 0], start_ns, end_ns)])

    # (b) the first state array the physics published after it received the spring (or wrench) of a pose.
    state_publish = physics["state"]  # (stamp [ns], publish time [ns]) in publish order
    order = np.argsort(wrench_at_physics.sent_stamps_ns)
    physics_receive_ns = wrench_at_physics.sent_stamps_ns[order] + wrench_at_physics.latencies_ns[order]
    pose_ns = wrench_at_physics.sent_stamps_ns[order]
    index = first_at_or_after(physics_receive_ns, state_publish[:, 1])
    answered = index < state_publish.shape[0]
    pose_ns, physics_receive_ns, index = pose_ns[answered], physics_receive_ns[answered], index[answered]
    state_stamp_ns = state_publish[index, 0]
    state_published_ns = state_publish[index, 1]
    stamps, first = np.unique(probe_states[:, 0], return_index=True)
    delivered = np.isin(state_stamp_ns, stamps)
    state_received_ns = probe_states[first[np.searchsorted(stamps, state_stamp_ns[delivered])], 1]
    states_in_window = state_publish[in_window(state_publish[:, 1], start_ns, end_ns)]
    states_seen = np.isin(states_in_window[:, 0], probe_states[:, 0]).sum()

    tick = physics["tick"][:, 1:] if "tick" in physics.files else np.zeros((0, 3), dtype=np.int64)  # duration, steps, answer
    answer_steps = tick[tick[:, 2] == 1, 1]
    pose_cost = stiffness["pose_cost"]
    cost = {
        "controller_pose_callback": latency_table(pose_cost),
        "controller_max_pose_rate_hz": float(1e9 / pose_cost.mean()) if pose_cost.size else math.nan,
        "physics_ms_per_step": float(tick[:, 0].sum() / max(1, tick[:, 1].sum()) * 1e-6) if tick.size else math.nan,
        "physics_tick": latency_table(tick[:, 0]) if tick.size else latency_table([]),
        # the steps an answer to new hand input took before its state could leave (core/scene_clock.TickPhase)
        "physics_steps_per_answer_p50_p90": (np.percentile(answer_steps, [50, 90]).tolist() if answer_steps.size
                                             else [math.nan, math.nan]),
    }
    return {
        "cost": cost,
        "latency": {
            "pose_to_controller": latency_table(pose_at_controller.latencies_ns),
            "pose_to_spring_published": latency_table(spring_published.latencies_ns),
            "pose_to_wrench_at_probe": latency_table(wrench_at_probe.latencies_ns),
            "pose_to_wrench_at_physics": latency_table(wrench_at_physics.latencies_ns),
            "wrench_at_physics_to_state_published": latency_table(state_published_ns - physics_receive_ns),
            "pose_to_state_published": latency_table(state_published_ns - pose_ns),
            "pose_to_state_received": latency_table(state_received_ns - pose_ns[delivered]),
        },
        "loss": {
            "poses_to_controller": loss_counts(sent.size, sent.size - pose_at_controller.missing),
            "poses_to_wrenches_published": loss_counts(sent.size, sent.size - wrench_published.missing),
            "wrenches_published_to_physics": loss_counts(sent.size - wrench_published.missing,
                                                         sent.size - wrench_at_physics.missing),
            "wrenches_published_to_probe": loss_counts(sent.size - wrench_published.missing,
                                                       sent.size - wrench_at_probe.missing),
            "states_published_to_probe": loss_counts(states_in_window.shape[0], int(states_seen)),
        },
        "poses_sent": int(sent.size),
        "pose_rate_hz": float(sent.size / ((end_ns - start_ns) * 1e-9)),
        "driver_late_periods": int(driver["late"]),
        "physics_steps_behind": int(physics["steps_behind"]),
        "state_rate_hz": float(states_in_window.shape[0] / ((end_ns - start_ns) * 1e-9)),
        "poses_sharing_a_state": float(pose_ns.size / max(1, np.unique(state_stamp_ns).size)),
        # the share of the poses that reached the physics whose own arrival moved the held spring
        "poses_moving_the_spring_percent": float(100.0 * moved_first.sent_stamps_ns.size
                                                 / max(1, wrench_at_physics.sent_stamps_ns.size)),
        "cdf_ms": {
            "percent": CDF_PERCENTS,
            "pose_to_wrench_at_probe": cdf_points(wrench_at_probe.latencies_ns),
            "pose_to_state_received": cdf_points(state_received_ns - pose_ns[delivered]),
        },
    }


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (len(results) + 1) // 2  # legend rows below the plots
    figure, axes = plt.subplots(1, 2, figsize=(10, 4.0 + 0.14 * rows), sharex=True, sharey=True)
    # One colour per layout and rates; the baseline (the spring moved by the controller's springs only) dashed.
    colours: dict[tuple, object] = {}
    for axis, key, title in ((axes[0], "pose_to_wrench_at_probe", "(a) hand pose -> /hand/wrench"),
                             (axes[1], "pose_to_state_received", "(b) hand pose -> /parts/states")):
        for result in results:
            values_ms = result["cdf_ms"][key]
            if not values_ms:
                continue
            case = (result.get("transport", "loopback"), result["layout"], result["pose_rate_hz_nominal"],
                    result["publish_rate_hz"])
            colour = colours.setdefault(case, plt.get_cmap("tab10")(len(colours) % 10))
            baseline = result.get("follow_hand_pose") is False
            axis.plot(values_ms, np.asarray(result["cdf_ms"]["percent"]) / 100.0, color=colour,
                      linestyle="--" if baseline else "-",
                      label=f"{case[0]}, {case[1]}, poses {case[2]:g} Hz, states {case[3]:g} Hz"
                            + (", spring only" if baseline else ""))
        targets: dict[float, list[str]] = {}
        for (layout, pose_rate), target in TARGET_P99_MS.items():
            targets.setdefault(target, []).append(f"{layout} {pose_rate:g} Hz")
        for target, cases in targets.items():
            if key == "pose_to_state_received":
                axis.axvline(target, color="grey", linestyle=":", linewidth=1)
                axis.text(target, 0.12, f" p99 target: {', '.join(cases)}", rotation=90, fontsize=6, color="grey")
        axis.axhline(0.99, color="grey", linewidth=0.5)
        axis.set_xscale("log")
        axis.set_xlabel("latency [ms] (log)")
        axis.set_title(title, fontsize=10)
        axis.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("fraction of poses (CDF)")
    handles, labels = axes[1].get_legend_handles_labels()
    figure.tight_layout(rect=(0, 0.04 + 0.035 * rows * 4.6 / (4.0 + 0.14 * rows), 1, 1))
    figure.legend(handles, labels, fontsize=7, loc="lower center", ncol=2)  # below the plots: none covers a curve
    figure.savefig(path, dpi=80)
    plt.close(figure)


def _label(r: dict) -> list[object]:
    return [r.get("transport", "loopback"), r["layout"], int(round(r["pose_rate_hz_nominal"])), int(r["publish_rate_hz"]),
            "pose" if r.get("follow_hand_pose") else "spring"]  # (a case from before follow_hand_pose: the spring)


LABEL = ["transport", "layout", "poses [Hz]", "states [Hz]", "spring moved by"]


def _bare_hop_text(meta: dict) -> list[str]:
    """The bare hop's figures (bare_hop) as a paragraph; none for a report measured without them."""
    hops = meta.get("bare_hop")
    if not hops:
        return []
    figures = "; ".join(f"{when} the cases p50 {h['p50_ms']:.2f} / p99 {h['p99_ms']:.2f} / max {h['max_ms']:.2f} ms"
                        for when, h in hops.items())
    return ["", f"The floor of one hop on this host: a PoseStamped at {HOP_RATE_HZ:g} Hz from the probe to an otherwise "
            f"idle process on a node's executor, stamp to callback, {HOP_SECONDS:g} s each ({figures}). The path from "
            "the hand to the part crosses two such hops (driver to physics, physics to reader)."]


def write_report(results: list[dict], meta: dict, path: Path) -> None:
    lines = ["# Graph latency: hand pose in at 1 kHz, hand wrench and part state out", "",
             "Written by `bench/graph_latency.py`. Reproduce with", "",
             "```sh", meta["command"], "```", "",
             f"Machine: {meta['machine']}. Measured {meta['date']}; each 1 kHz case measures {meta['duration_s']:g} s "
             "of hand poses with the peg held (after the grasp and 2 s of settling); the reference cases at "
             f"{meta['reference_rate']:g} Hz measure {min(meta['duration_s'], 20.0):g} s. Load average before "
             f"the run: {meta['load_before']} (other jobs shared the machine).", *_bare_hop_text(meta), "",
             "Layouts: `composed` is `virdas_ros.session.graph.ComposedGraph` (constraint manager, stiffness controller "
             "and physics on one executor in one process, rclpy's EventsExecutor) without its synthetic drivers; "
             "`separate` is one process per node, as `virdas_ros.session.launch` starts them. In both, a driver process "
             "publishes `/hand/pose` and this benchmark's probe process grasps the peg and listens.", "",
             "Latencies are wall-clock (`CLOCK_REALTIME`, shared by every process): a pose's stamp is the time "
             "the driver published it; (a) ends when the probe receives the `/hand/wrench` with the "
             "same stamp (its callback's time); (b) ends when the probe's DDS reader receives the first `/parts/states` "
             "that the physics published after it had received that pose or its hand spring (or wrench) (the first state "
             "that can reflect the pose; the reader's receive time, so the probe's own wake-ups do not count). "
             "The physics and the stiffness controller run as their own classes with a recording layer "
             "(receive and publish times appended to a list), so the hops inside the graph are measured too. "
             "Losses: the driver stops first and the graph drains before it is stopped, so what is missing was "
             "dropped (a full KEEP_LAST queue), not in flight.", ""]
    header = [*LABEL, "(a) p50", "(a) p99", "(a) max", "(b) p50", "(b) p99", "(b) max", "target (b) p99", "reached",
              "stretch (b) p99", "reached", "steal [%]", "host step [us]"]
    rows = []
    for r in results:
        a, b = r["latency"]["pose_to_wrench_at_probe"], r["latency"]["pose_to_state_received"]
        target, stretch = _target(r, TARGET_P99_MS), _target(r, STRETCH_P99_MS)
        rows.append([*_label(r), a["p50_ms"], a["p99_ms"], a["max_ms"], b["p50_ms"], b["p99_ms"], b["max_ms"],
                     "-" if target is None else f"{target:g} ms", _verdict(b["p99_ms"], target),
                     "-" if stretch is None else f"{stretch:g} ms", _verdict(b["p99_ms"], stretch),
                     f"{r.get('steal_percent', math.nan):.1f}", f"{r.get('host_bare_step_us', math.nan):.0f}"])
    lines += ["## Latency [ms]", "", "(a) hand pose -> `/hand/wrench` (the stiffness controller, exact match by "
              "stamp); (b) hand pose -> `/parts/states` that reflects it (end to end). `steal`: the share of the "
              "window's CPU time the hypervisor gave to other guests while this machine's CPUs had work "
              "(`steal` in /proc/stat, psutil): time no process here could run, whatever it did. `host step`: the "
              "median bare Bullet step of the mechanism's world, timed in this process just before the case's graph "
              "starts: the host's speed at the time (44 us when this machine is quiet, up to twice that in its "
              "slow phases).", "",
              markdown_table(header, rows), "", "![CDF](graph_latency_cdf.png)", ""]
    hop_header = [*LABEL, "pose -> controller", "pose -> spring published", "pose -> hand input at physics",
                  "hand input at physics -> state published", "pose -> state published", "pose -> state received",
                  "poses moving the spring [%]"]
    hop_rows = []
    for r in results:
        cells = _label(r)
        for key in ("pose_to_controller", "pose_to_spring_published", "pose_to_wrench_at_physics",
                    "wrench_at_physics_to_state_published", "pose_to_state_published", "pose_to_state_received"):
            t = r["latency"].get(key)  # (no spring publishes in reports written before they were recorded)
            cells.append("-" if t is None else f"{t['p50_ms']:.3f} / {t['p99_ms']:.3f} / {t['max_ms']:.2f}")
        moving = r.get("poses_moving_the_spring_percent")
        hop_rows.append([*cells, "-" if moving is None else f"{moving:.1f}"])
    lines += ["## Where the time goes: hops, p50 / p99 / max [ms]", "", "The hand's input to the physics is the "
              "first of the hand pose itself, where it moved the held spring on (`follow_hand_pose`; its share in "
              "the last column), and the controller's spring of that pose (the wrench in wrench mode); the "
              "`pose -> ...` columns run from the pose's stamp.", "",
              markdown_table(hop_header, hop_rows), ""]
    cost_header = [*LABEL, "controller per pose p50 / p99 [ms]", "controller max pose rate [Hz]",
                   "physics per step [ms]", "physics steps per answer p50 / p90", "physics steps behind"]
    cost_rows = []
    for r in results:
        c = r["cost"]
        cost_rows.append([*_label(r), f"{c['controller_pose_callback']['p50_ms']:.3f} / "
                          f"{c['controller_pose_callback']['p99_ms']:.3f}", f"{c['controller_max_pose_rate_hz']:.0f}",
                          c["physics_ms_per_step"], "{:.0f} / {:.0f}".format(*c.get("physics_steps_per_answer_p50_p90",
                                                                                     [math.nan, math.nan])),
                          r["physics_steps_behind"]])
    lines += ["## Service times", "", "Time inside the stiffness controller's hand-pose callback (the wrench and "
              "the stiffness state are published from it) and the physics' wall time per engine step (ticks "
              "included, publishing included). `max pose rate` is 1 / mean callback time: the highest input rate "
              "the controller could follow with a core to itself. `steps per answer`: the steps the physics took "
              "after new hand input before the state answering it could leave (`tick_lead_s` brings the tick "
              "before it forward, so that most were taken already).", "", markdown_table(cost_header, cost_rows), ""]
    loss_header = [*LABEL, "poses sent", "pose rate [Hz]", "poses -> wrenches published",
                   "wrenches published -> physics", "wrenches published -> probe", "states published -> probe",
                   "poses per state", "held at the end"]
    loss_rows = []
    for r in results:
        loss = r["loss"]

        def lost(hop: str) -> str:
            return f"{loss[hop]['lost']} ({loss[hop]['lost_percent']:.2f} %)"
        loss_rows.append([*_label(r), r["poses_sent"], r["pose_rate_hz"],
                          lost("poses_to_wrenches_published"), lost("wrenches_published_to_physics"),
                          lost("wrenches_published_to_probe"), lost("states_published_to_probe"),
                          r["poses_sharing_a_state"], r.get("held_at_end") or "nothing"])
    lines += ["## Message loss (lost, share of sent)", "", "`poses per state`: how many poses share the first "
              "state array that reflects them.", "", markdown_table(loss_header, loss_rows), ""]
    names = sorted({n for r in results for n in r["cpu_percent_of_one_core"]})
    cpu_header = [*LABEL, *names, "machine (per core)"]
    cpu_rows = []
    for r in results:
        cpu = r["cpu_percent_of_one_core"]
        cpu_rows.append([*_label(r), *[f"{cpu[n]:.0f}" if n in cpu else "" for n in names],
                         " / ".join(f"{v:.0f}" for v in r["machine_cpu_percent_per_core"])])
    lines += ["## CPU [% of one core] over the measured window", "",
              "psutil per process (user + system time over wall time). `graph` is the composed process "
              "(all three nodes); in the separate layout each node is its own process. The driver and the "
              "probe belong to the benchmark, not to the graph. `machine` is psutil's per-core load, every "
              "process on the host included.", "", markdown_table(cpu_header, cpu_rows), ""]
    lines += meta["discussion"]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _served(r: dict) -> float:
    """Poses per second that gave a wrench."""
    return r["pose_rate_hz"] * (1.0 - r["loss"]["poses_to_wrenches_published"]["lost_percent"] / 100.0)


def discussion(results: list[dict]) -> list[str]:
    """The targets, reached or missed, and what limits the latency, in words drawn from the figures."""
    from virdas_ros.ros.topics import STREAM_QOS

    depth = STREAM_QOS.depth
    out = ["## Targets", ""]
    for r in results:
        b = r["latency"]["pose_to_state_received"]
        for kind, table in (("target", TARGET_P99_MS), ("stretch target", STRETCH_P99_MS)):
            target = _target(r, table)
            if target is None:
                continue
            verdict = ("reached" if b["p99_ms"] <= target
                       else f"missed by {b['p99_ms'] - target:.1f} ms ({b['p99_ms'] / target:.1f}x)")
            dropped = r["loss"]["poses_to_wrenches_published"]["lost_percent"]
            out.append(f"- {r.get('transport', 'loopback')}, {r['layout']}, poses at {r['pose_rate_hz_nominal']:g} Hz, "
                       f"states at {r['publish_rate_hz']:g} Hz: end-to-end p99 {b['p99_ms']:.1f} ms against the "
                       f"{kind} of {target:g} ms: **{verdict}**; {dropped:.1f} % of the poses gave no wrench of their "
                       "own (separate: superseded by a newer pose already waiting, `newest_pose_only`; composed: "
                       "dropped from the queue).")
    out += ["", "## What limits the latency", "",
            "At 1 kHz the graph does not keep up with its input, and then the latency is a queue's, not a "
            "computation's. Every stream uses `STREAM_QOS` (reliable, KEEP_LAST depth "
            f"{depth}): a subscriber that serves fewer poses per second than arrive keeps the newest {depth} "
            f"poses and drops older ones, so a pose waits at least depth / arrival rate = {depth / POSE_RATE_HZ:g} s "
            "before its callback runs (more while the publisher's reliable history of the same depth fills too), "
            "and the share of poses dropped is 1 - service rate / arrival rate:", ""]
    for r in results:
        if r["pose_rate_hz_nominal"] != POSE_RATE_HZ:
            continue
        served = _served(r)
        cost = r["cost"]["controller_pose_callback"]
        cpu = r["cpu_percent_of_one_core"]
        share = cpu.get("stiffness_controller", cpu.get("graph", math.nan))
        waited = r["latency"]["pose_to_controller"]
        out.append(f"- {r['layout']}, states at {r['publish_rate_hz']:g} Hz: the stiffness controller served "
                   f"{served:.0f} poses/s (its hand-pose callback: p50 {cost['p50_ms']:.2f} ms, mean "
                   f"{cost['mean_ms']:.2f} ms, p99 {cost['p99_ms']:.1f} ms; its process at {share:.0f} % of one core); "
                   f"pose -> controller p50 {waited['p50_ms'] / 1000:.2f} s, p99 {waited['p99_ms'] / 1000:.2f} s; "
                   f"the physics used {r['cost']['physics_ms_per_step']:.2f} ms of wall time per 1 ms step.")
    references = [r for r in results if r["pose_rate_hz_nominal"] != POSE_RATE_HZ]
    if references:
        out += ["", f"Below that load (hand poses at {references[0]['pose_rate_hz_nominal']:g} Hz) nothing is "
                "dropped and nothing queues for long, and the figures show what the hops cost without saturation:", ""]
        for r in references:
            a, b = r["latency"]["pose_to_wrench_at_probe"], r["latency"]["pose_to_state_received"]
            hop = r["latency"]["pose_to_wrench_at_physics"]
            baseline = ("" if r.get("follow_hand_pose") is not False
                        else " (baseline: the spring moved by the controller's springs only)")
            out.append(f"- {r['layout']}, states at {r['publish_rate_hz']:g} Hz{baseline}: pose -> wrench "
                       f"p50 {a['p50_ms']:.2f} ms "
                       f"(p99 {a['p99_ms']:.1f} ms); pose -> hand input at the physics p50 {hop['p50_ms']:.1f} ms; end to "
                       f"end p50 {b['p50_ms']:.1f} ms (p99 {b['p99_ms']:.1f} ms).")
    at_1khz = [r for r in results if r["pose_rate_hz_nominal"] == POSE_RATE_HZ]
    mean_cost_ms = float(np.mean([r["cost"]["controller_pose_callback"]["mean_ms"] for r in at_1khz])) if at_1khz else math.nan
    machine = [float(np.mean(r["machine_cpu_percent_per_core"])) for r in at_1khz]
    references_cost = [r["cost"]["controller_pose_callback"]["p50_ms"] for r in references if r["layout"] == "separate"]
    fast_cost = [r["cost"]["controller_pose_callback"]["p50_ms"] for r in at_1khz if r["layout"] == "separate"]
    out += ["", "What limits it, by weight:", "",
            f"- **Python service time per pose.** The stiffness controller's hand-pose callback takes "
            f"{mean_cost_ms:.2f} ms on average over the 1 kHz cases (the part states' intake, the free-motion "
            "analysis, the spring update, three publications), against a budget of 1 ms per pose."
            + (f" With poses at 100 Hz the same callback takes {references_cost[0]:.2f} ms at p50 against "
               f"{fast_cost[0]:.2f} ms at 1 kHz: a process that sleeps between poses meets cold caches and a "
               "sleeping core at each one." if references_cost and fast_cost else ""),
            f"- **Two cores for five busy processes** (three nodes, the driver, the probe): the two cores "
            f"averaged {min(machine, default=math.nan):.0f} to {max(machine, default=math.nan):.0f} % busy in "
            "the 1 kHz cases, so every process also waits for a core. The composed layout serializes "
            "everything on one executor instead."]
    by_key = {(r.get("transport", "loopback"), r["layout"], r["publish_rate_hz"]): r for r in at_1khz}
    for transport, layout in sorted({key[:2] for key in by_key}):
        slow, fast = by_key.get((transport, layout, 100.0)), by_key.get((transport, layout, 1000.0))
        if slow and fast:
            p_slow = slow["latency"]["pose_to_state_received"]["p50_ms"]
            p_fast = fast["latency"]["pose_to_state_received"]["p50_ms"]
            word = ("about the same" if abs(p_fast - p_slow) < 0.1 * p_slow
                    else "worse" if p_fast > p_slow else "better")
            if _served(fast) < 0.9 * _served(slow):
                why = ("each state array costs a Python callback in the stiffness controller and in the "
                       "constraint manager, so the faster state stream took time from the pose path (the "
                       f"controller served {_served(fast):.0f} poses/s against {_served(slow):.0f})")
            else:
                why = (f"the controller served as many poses ({_served(fast):.0f} poses/s against "
                       f"{_served(slow):.0f}); the difference is downstream of it")
            if word == "about the same":
                word += " (the queue pins it near 1 s; the losses carry the difference)"
            out.append(f"  - {transport}, {layout}: states at 1000 Hz instead of 100 Hz made the end-to-end p50 {word} "
                       f"({p_fast:.2f} ms against {p_slow:.2f} ms): {why}.")
    for r in at_1khz:
        if r["layout"] != "separate":
            continue
        at_physics = r["latency"]["pose_to_wrench_at_physics"]["p50_ms"]
        at_probe = r["latency"]["pose_to_wrench_at_probe"]["p50_ms"]
        lost = r["loss"]["wrenches_published_to_physics"]["lost_percent"]
        if at_physics > at_probe + 10.0:
            out.append(f"- **The physics' own queue** (separate, states at {r['publish_rate_hz']:g} Hz): the "
                       f"wrench reaches the physics {at_physics - at_probe:.0f} ms later than the probe (p50) and "
                       f"{lost:.1f} % of the published wrenches are dropped there. The physics process spends "
                       f"{r['cost']['physics_ms_per_step']:.2f} ms of wall time per 1 ms step in its timer while it "
                       f"gets {r['cpu_percent_of_one_core'].get('physics', math.nan):.0f} % of a core, so its "
                       "executor has little time left for the wrench subscription, whose queue fills as well "
                       "(the likely mechanism; the executor itself was not traced).")
    out += ["- **The state period.** The physics does not wait for its next tick: as a hand pose (or a spring) "
            "moves the held spring on it takes the steps due and publishes their state (`step_on_spring`), so the "
            "wait is those steps' own time: one step with a state every step (1 kHz), the steps since the last tick "
            "(up to ten) with states at 100 Hz: compare the hop `hand input at physics -> state published` of the "
            "two state rates.",
            "- **The host.** `steal` and `host step` in the first table: time the hypervisor gave to other guests, "
            "and the host's speed before the case (docs/benchmarks.md, \"Graph latency: what its tail follows\": "
            "at 100 Hz every hop wakes an idle virtual CPU, which this machine halts at once).", "",
            "In the separate layout the controller takes every pose waiting and acts on the newest "
            "(`newest_pose_only`) and sends its spring before it reads the part states, and the physics applies "
            "every waiting spring in order, so neither works through a stale queue; the composed graph keeps one "
            "update per pose, since it replays recordings on one executor. Where the physics follows the hand "
            "pose itself (`spring moved by` pose) the part state no longer waits for the controller, so a "
            "controller that queues at 1 kHz delays its wrench (a) and its gains, not (b). What would reach the "
            "stretch targets (not done): fewer and cheaper wake-ups of the physics (its pose and state-publish "
            "path in Python), and a core per busy node.", ""]
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        name, rest = argv[1], argv[2:]
        if name == "composed":
            return _child_composed(rest)
        if name == "driver":
            return _child_driver(rest)
        if name == "hop_reader":
            return _child_hop_reader(rest)
        return _child_node(name, rest)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="measured seconds per case (default 60)")
    parser.add_argument("--rates", default="100,1000", help="physics publish_rate_hz values (default 100,1000)")
    parser.add_argument("--modes", default="composed,separate", help="layouts (default composed,separate)")
    parser.add_argument("--reference-rate", type=float, default=100.0,
                        help="also run each layout and state rate with hand poses at this rate [Hz], below saturation (0: no)")
    parser.add_argument("--transports", default="loopback",
                        help="DDS transports, comma-separated: loopback (the graph's), shm (default loopback)")
    parser.add_argument("--spring-only-baseline", action="store_true",
                        help="after each case at the reference rate run it again with the physics moving the held spring "
                             "only with the controller's springs (follow_hand_pose false): the baseline in the same run")
    parser.add_argument("--out", type=Path, default=OUT_DIR, help="where to write graph_latency.{md,json,_cdf.png}")
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite the report and the plot from graph_latency.json without measuring")
    options = parser.parse_args(argv)
    if options.report_only:
        saved = json.loads((options.out / "graph_latency.json").read_text(encoding="utf-8"))
        publish(saved["cases"], saved["meta"], options.out)
        return 0
    from virdas_ros.ros.dds_profile import PROFILE_VARIABLES, transport_environment

    transports = [t.strip() for t in options.transports.split(",") if t.strip()]
    for transport in transports:
        transport_environment(transport)  # an unknown name fails here, before anything runs
    if len(transports) > 1:
        return _run_transports(argv, transports, options.out)
    transport = transports[0]
    import platform

    import psutil
    import rclpy
    from rclpy.context import Context

    from virdas_ros.testing.ros_harness import free_domain_id

    load_before = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    modes = [m.strip() for m in options.modes.split(",") if m.strip()]
    rates = [float(r) for r in options.rates.split(",") if r.strip()]
    results = []
    tmp = tempfile.mkdtemp(prefix="graph_latency_")  # kept: the nodes' logs and records of every case
    print(f"logs and records in {tmp}", flush=True)
    with free_domain_id() as domain_id:
        for name in PROFILE_VARIABLES:
            os.environ.pop(name, None)
        os.environ.update(transport_environment(transport))  # the probe's transport too: before rclpy.init
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "PYTHONUNBUFFERED": "1"}
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
        probe = Probe(context)
        try:
            cases = [(layout, rate, POSE_RATE_HZ, options.duration, True) for layout in modes for rate in rates]
            if options.reference_rate > 0:  # the same graph below saturation: the floor of each hop
                for layout in modes:
                    for rate in rates:
                        cases.append((layout, rate, options.reference_rate, min(options.duration, 20.0), True))
                        if options.spring_only_baseline:  # right after: the host's phase is the same
                            cases.append((layout, rate, options.reference_rate, min(options.duration, 20.0), False))
            hops = {"before": bare_hop(probe, env, Path(tmp))}
            print(f"bare hop: p50 {hops['before']['p50_ms']:.2f} p99 {hops['before']['p99_ms']:.2f} ms", flush=True)
            for layout, rate, pose_rate, duration, follow in cases:
                print(f"{layout}, physics publish_rate_hz {rate:g}, hand poses at {pose_rate:g} Hz"
                      + ("" if follow else ", the spring moved only by the controller's springs"), flush=True)
                results.append(run_case(layout, rate, duration, Path(tmp), env, probe,
                                        lambda text: print(text, flush=True), pose_rate_hz=pose_rate,
                                        follow_hand_pose=follow))
                results[-1]["transport"] = transport
                if results:
                    b = results[-1]["latency"]["pose_to_state_received"]
                    a = results[-1]["latency"]["pose_to_wrench_at_probe"]
                    print(f"  (a) p50 {a['p50_ms']:.3f} p99 {a['p99_ms']:.3f} max {a['max_ms']:.2f} ms; "
                          f"(b) p50 {b['p50_ms']:.3f} p99 {b['p99_ms']:.3f} max {b['max_ms']:.2f} ms", flush=True)
            hops["after"] = bare_hop(probe, env, Path(tmp))
        finally:
            probe.node.destroy_node()
            rclpy.try_shutdown(context=context)
    command = ".venv/bin/python bench/graph_latency.py" + ("" if options.duration == 60 else f" --duration {options.duration:g}")
    command += "" if options.rates == "100,1000" else f" --rates {options.rates}"
    command += "" if options.reference_rate == 100 else f" --reference-rate {options.reference_rate:g}"
    command += "" if transport == "loopback" else f" --transports {transport}"
    command += " --spring-only-baseline" if options.spring_only_baseline else ""
    meta = {"command": command, "duration_s": options.duration, "date": time.strftime("%Y-%m-%d %H:%M"),
            "machine": f"{psutil.cpu_count()} cores ({platform.processor() or platform.machine()}), "
                       f"{platform.system()} {platform.release()}, Python {platform.python_version()}, rclpy with Fast DDS",
            "load_before": load_before, "reference_rate": options.reference_rate, "bare_hop": hops}
    options.out.mkdir(parents=True, exist_ok=True)
    (options.out / "graph_latency.json").write_text(json.dumps({"meta": meta, "cases": results}, indent=1),
                                                    encoding="utf-8")
    publish(results, meta, options.out)
    return 0


def _run_transports(argv: list[str], transports: list[str], out: Path) -> int:
    """Each transport in its own invocation, one after the other; one report of all their cases."""
    forwarded, skip = [], False
    for argument in argv:  # this invocation's options, without --transports and --out
        if skip:
            skip = False
            continue
        if argument in ("--transports", "--out"):
            skip = True
            continue
        if not argument.startswith(("--transports=", "--out=")):
            forwarded.append(argument)
    cases, meta = [], None
    for transport in transports:
        part = Path(tempfile.mkdtemp(prefix=f"graph_latency_{transport}_"))
        print(f"=== transport {transport} (report part in {part})", flush=True)
        code = subprocess.call([_python(), str(Path(__file__).resolve()), *forwarded, "--transports", transport,
                                "--out", str(part)])
        if code != 0:
            return code
        saved = json.loads((part / "graph_latency.json").read_text(encoding="utf-8"))
        cases += saved["cases"]
        meta = meta or saved["meta"]
    meta["command"] = " ".join([".venv/bin/python bench/graph_latency.py", *forwarded, "--transports", ",".join(transports)])
    out.mkdir(parents=True, exist_ok=True)
    (out / "graph_latency.json").write_text(json.dumps({"meta": meta, "cases": cases}, indent=1), encoding="utf-8")
    publish(cases, meta, out)
    return 0


def publish(results: list[dict], meta: dict, out: Path) -> None:
    """Write graph_latency.md and graph_latency_cdf.png from the figures."""
    plot(results, out / "graph_latency_cdf.png")
    write_report(results, {**meta, "discussion": discussion(results)}, out / "graph_latency.md")
    print(f"wrote {out / 'graph_latency.md'}")


if __name__ == "__main__":
    sys.exit(main())
