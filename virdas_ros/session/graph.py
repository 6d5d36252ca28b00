"""The VIRDAS-ROS graph composed in one process: every node on one context.

``virdas run``, ``virdas demo`` and the end-to-end tests build the graph here. Each node is
the same class its console script runs, talking to the others only through topics, so a
composed session and one run as separate processes exercise the same code.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from virdas_ros.physics.interface import MODES
from virdas_ros.ros.executors import COMPOSED_EXECUTOR, make_executor
from virdas_ros.ros.node_main import start_up_heap_frozen

if TYPE_CHECKING:
    from virdas_ros.nodes.bag_player import BagPlayer
    from virdas_ros.nodes.session_recorder import SessionRecorder
    from virdas_ros.nodes.stiffness_controller import StiffnessControllerNode
    from virdas_ros.view.process import ViewProcess

NodeT = TypeVar("NodeT", bound=Node)

DEFAULT_PHYSICS_RATE_HZ = 1000.0  # the physics node's rate_hz default
RECORDER_POLL_PERIOD_S = 0.005  # how often the recorder's thread takes what waits on its subscriptions
INPUT_RATE_HZ = 100.0             # hand poses and glove samples (the recordings, the synthetic drivers)
CATCH_UP_INPUT_PERIODS = 10       # on the wall clock, a late physics tick catches up this many input periods at most


@dataclass
class GraphOptions:
    """What to run. ``bag``: a recording of hand pose and glove (else synthetic drivers).

    ``record``: an MCAP file for the whole session (every topic). ``duration_s``: stop after this
    much session time (default: the bag's length plus ``settle_s``). A bag is replayed on simulated
    time (lockstep: the player's /clock, advanced as the graph keeps up; docs/simulated-time.md)
    unless ``real_time``, which plays it on the wall clock as live input would come. ``view``: the
    web view node's parameters (docs/web-view.md), None for no view; with ``virtual_hand`` true
    it is the hand and glove driver in place of the synthetic ones. The view runs as a process of its
    own (``ViewProcess``), so that its server threads never take the physics' GIL;
    ``view_in_process`` puts it on the graph's executor instead, the layout the view benchmark
    compares with (bench/web_view_bench.py).
    """

    scene: Path
    bag: Path | None = None
    mode: str = "physical"
    record: Path | None = None
    duration_s: float | None = None
    settle_s: float = 1.0
    rate: float = 1.0
    real_time: bool = False
    physics_rate_hz: float | None = None
    experience_table: Path | None = None
    extra_parameters: dict[str, dict[str, object]] = field(default_factory=dict)
    view: dict[str, object] | None = None
    view_in_process: bool = False

    @property
    def lockstep(self) -> bool:
        """Whether the session runs on simulated time (a replayed bag, unless ``real_time``)."""
        return self.bag is not None and not self.real_time


def serve_queued_events(executor, limit: int = 100) -> None:
    """Let ``executor`` serve the events already queued, e.g. for nodes just removed, before they are destroyed:
    rclpy's EventsExecutor dispatches those too, and a destroyed subscription's handle raises."""
    for _ in range(limit):
        executor.spin_once(timeout_sec=0.0)


class RecorderThread:
    """Runs a :class:`SessionRecorder` that no executor spins: takes what waits on its subscriptions
    every ``RECORDER_POLL_PERIOD_S`` (``poll``), and runs its discovery and flushing, until stopped."""

    def __init__(self, recorder: SessionRecorder) -> None:
        self.recorder = recorder
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._record, name="session_recorder", daemon=True)
        self._thread.start()

    def _record(self) -> None:
        recorder = self.recorder
        next_discovery_s = 0.0
        while not self._stop.is_set() and recorder.context.ok():
            recorder.poll()
            if time.monotonic() >= next_discovery_s:
                recorder.discover()
                next_discovery_s = time.monotonic() + recorder.discovery_period_s
            recorder.writer.flush_if_due()
            self._stop.wait(RECORDER_POLL_PERIOD_S)
        recorder.poll()

    def stop(self) -> None:
        """Record what is still waiting and end the thread (the recorder stays, for its owner to destroy)."""
        self._stop.set()
        self._thread.join(timeout=5.0)


def _number(value: object, what: str) -> float:
    if isinstance(value, (int, float, str)):
        return float(value)
    raise TypeError(f"{what} must be a number, got {value!r}")


def _overrides(values: dict[str, object]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


class ComposedGraph:
    """Builds the nodes of one session on ``context`` and spins them.

    The session's nodes share one ``EventsExecutor`` (rclpy's, which serves callbacks as their
    events arrive, at a fraction of the CPU of ``SingleThreadedExecutor``: docs/simulated-time.md).
    The recorder needs each message's info (publication sequence number, receive time), which that
    executor cannot pass: a thread of its own takes what waits on its subscriptions every few
    milliseconds (:meth:`SessionRecorder.poll`) and runs its discovery and flushing.
    """

    def __init__(self, options: GraphOptions, context: Context) -> None:
        self.view_process: ViewProcess | None = None  # the web view, unless options.view_in_process
        try:
            self._build(options, context)
        except BaseException:
            if self.view_process is not None:  # a process outlives a failed graph: stop it
                self.view_process.stop()
            raise

    def _build(self, options: GraphOptions, context: Context) -> None:
        from virdas_ros.nodes.constraint_manager import ConstraintManagerNode
        from virdas_ros.nodes.physics import PhysicsNode
        from virdas_ros.nodes.stiffness_controller import StiffnessControllerNode

        if options.mode not in MODES:
            from virdas_ros.core.errors import InputError

            raise InputError(f"mode must be one of {', '.join(MODES)}, got {options.mode!r}")
        if (options.view or {}).get("virtual_hand") and options.bag is not None:
            from virdas_ros.core.errors import InputError

            raise InputError("the virtual hand drives the hand itself: it cannot be used with a bag")
        self.options = options
        self.context = context
        self._started_s = time.monotonic()
        # Set (from a SIGINT handler, say) to end run() early, as a planned end would: nodes stopped, recording closed.
        self.interrupted = threading.Event()
        self.executor = make_executor(context, default=COMPOSED_EXECUTOR)
        self._recorder_thread: RecorderThread | None = None
        self.nodes: dict[str, Node] = {}
        self._parameters: dict[str, dict[str, object]] = {}
        scene = str(options.scene)
        extra = options.extra_parameters
        sim_time = {"use_sim_time": True} if options.lockstep else {}
        if options.view is not None and not options.view_in_process:
            from virdas_ros.view.process import ViewProcess

            # First, so that its start-up overlaps with the building of the nodes here.
            self.view_process = ViewProcess({"scene": scene, **options.view, **extra.get("web_view", {})},
                                            context.get_domain_id())

        # The recorder first, so that it hears everything from the first message on.
        if options.record is not None:
            from virdas_ros.nodes.session_recorder import SessionRecorder

            self._add("session_recorder", SessionRecorder, {
                "output": str(options.record), "all": True, "overwrite": True, **sim_time,
                **extra.get("session_recorder", {})})
        self._add("constraint_manager", ConstraintManagerNode, {"scene": scene, **sim_time,
                                                                **extra.get("constraint_manager", {})})
        # One thread runs every callback here, so a hand pose can wait behind a physics tick:
        # the tracker timeout must cover that wait, or a busy moment would read as a dropout.
        # And one update per recorded pose, in order: with one executor the physics and the
        # recording's hand poses are kept in step (see run()); acting on the newest pose only
        # would let the hand run ahead of its glove and of a physics that cannot keep up.
        stiffness = {"scene": scene, "newest_pose_only": False, **sim_time}
        if not options.lockstep:
            stiffness["tracker_timeout_s"] = 0.3
        if options.mode == "geometric":
            # No dynamics: no weight to carry, and a pure spring whose force over its stiffness is
            # the displacement the hand asks for.
            stiffness["mode"] = "geometric"
        if options.experience_table is not None:
            stiffness["experience_table"] = str(options.experience_table)
        self._add("stiffness_controller", StiffnessControllerNode, {**stiffness, **extra.get("stiffness_controller", {})})
        physics = {"scene": scene, "mode": options.mode, "use_clock_lockstep": options.lockstep, **sim_time}
        if options.physics_rate_hz is not None:
            physics["rate_hz"] = float(options.physics_rate_hz)
        # On the wall clock a tick that comes late catches up, taking the input that came meanwhile between
        # its publish periods, up to CATCH_UP_INPUT_PERIODS input periods (0.1 s); steps later than that
        # are given up and the simulation runs slower than real time. One input period gives up the steps
        # of every late wake-up: with a browser drawing the view on the same two cores the physics reached
        # 0.88 of real time so, 0.99 with ten (bench/web_view_bench.py).
        physics_rate_hz = options.physics_rate_hz or DEFAULT_PHYSICS_RATE_HZ
        if not options.lockstep:
            physics["max_steps_per_tick"] = max(1, int(round(CATCH_UP_INPUT_PERIODS * physics_rate_hz / INPUT_RATE_HZ)))
        self._add("physics", PhysicsNode, {**physics, **extra.get("physics", {})})
        virtual_hand = bool((options.view or {}).get("virtual_hand", False))
        if self.view_process is not None:
            self.view_process.wait_until_serving(lambda: self.executor.spin_once(timeout_sec=0.02))
        elif options.view is not None:
            from virdas_ros.nodes.web_view import WebViewNode

            self._add("web_view", WebViewNode, {"scene": scene, **options.view, **extra.get("web_view", {})})
        if options.bag is not None:
            from virdas_ros.nodes.bag_player import BagPlayer

            # The player starts paused and plays once the recorder hears every topic: nothing lost.
            player = {"bag": str(options.bag), "rate": float(options.rate), "start_paused": True}
            if options.lockstep:
                # Engine time 0 is the first clock; the clock runs on settle_s after the last message.
                player.update(lockstep=True, lockstep_tail_s=float(options.settle_s),
                              lockstep_step_s=1.0 / _number({**physics, **extra.get("physics", {})}.get(
                                  "publish_rate_hz", INPUT_RATE_HZ), "the physics' publish_rate_hz"))
            player_node = self._add("bag_player", BagPlayer, {**player, **extra.get("bag_player", {})})
            self._wait_for_recorder()
            self._wait_for_inputs(player_node)
            if player_node.playback_clock.resume():
                player_node.get_logger().info("resumed: the graph is up")
        elif virtual_hand:
            self._wait_for_recorder()  # the hand is the browser's: record it from its first pose
        else:
            from virdas_ros.nodes.glove_driver import GloveDriver
            from virdas_ros.nodes.tracker_driver import TrackerDriver

            self._add("tracker_driver", TrackerDriver, {"source": "synthetic", **extra.get("tracker_driver", {})})
            self._add("glove_driver", GloveDriver, {"source": "synthetic", **extra.get("glove_driver", {})})

    def node(self, name: str, node_class: type[NodeT]) -> NodeT:
        """The graph's node ``name``, checked to be a ``node_class`` (KeyError if the graph has no such node)."""
        node = self.nodes[name]
        if not isinstance(node, node_class):
            raise TypeError(f"the graph's node {name!r} is a {type(node).__name__}, not a {node_class.__name__}")
        return node

    def _recorder(self) -> SessionRecorder | None:
        if "session_recorder" not in self.nodes:
            return None
        from virdas_ros.nodes.session_recorder import SessionRecorder

        return self.node("session_recorder", SessionRecorder)

    def _player(self) -> BagPlayer | None:
        if "bag_player" not in self.nodes:
            return None
        from virdas_ros.nodes.bag_player import BagPlayer

        return self.node("bag_player", BagPlayer)

    def _stiffness(self) -> StiffnessControllerNode:
        from virdas_ros.nodes.stiffness_controller import StiffnessControllerNode

        return self.node("stiffness_controller", StiffnessControllerNode)

    def _wait_for_recorder(self, timeout_s: float = 15.0, settle_s: float = 0.5) -> None:
        """Spin until the recorder subscribes to every topic the graph's nodes publish."""
        recorder = self._recorder()
        if recorder is None:
            return
        published: set[str] = set()
        for name, node in self.nodes.items():
            if name != "session_recorder":
                publishers = node.get_publisher_names_and_types_by_node(node.get_name(), node.get_namespace())
                published |= {topic for topic, _ in publishers}
        if self.view_process is not None:
            published |= set(self.view_process.published_topics)
        wanted = {topic for topic in published if recorder.wants(topic)}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not wanted <= set(recorder.recorded_topics):
            self.executor.spin_once(timeout_sec=0.02)
        missing = wanted - set(recorder.recorded_topics)
        if missing:
            recorder.get_logger().warning(f"starting although not yet recording {sorted(missing)}")
        self.spin_for(settle_s)  # let the new subscriptions match their publishers

    def _wait_for_inputs(self, player: BagPlayer, timeout_s: float = 15.0) -> None:
        """Spin until every subscriber in the graph hears the player and the stiffness controller
        knows every part's state: a grasp is taken on the glove's closing edge only, and one that
        finds no part state is lost for good."""
        stiffness = self._stiffness()

        def subscribers(topic: str) -> int:
            view = int(self.view_process is not None and topic in self.view_process.subscribed_topics)
            return view + sum(1 for node in self.nodes.values() for s in node.subscriptions if s.topic_name == topic)

        def ready() -> bool:
            heard = all(publisher.get_subscription_count() >= subscribers(publisher.topic_name)
                        for publisher in player._topic_publishers.values())
            # On simulated time the first part states come with the first clock, before any input.
            return heard and (self.options.lockstep or set(stiffness.parts) <= set(stiffness.part_states))

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not ready():
            self.executor.spin_once(timeout_sec=0.02)
        if not ready():
            player.get_logger().warning("starting although not every node hears the player or has the part states")

    def _add(self, name: str, node_class: Callable[..., NodeT], parameters: dict[str, object]) -> NodeT:
        node = node_class(context=self.context, parameter_overrides=_overrides(parameters))
        self._parameters[name] = dict(parameters)
        self.nodes[name] = node
        if name == "session_recorder":
            from virdas_ros.nodes.session_recorder import SessionRecorder

            self._start_recorder_thread(self.node(name, SessionRecorder))
        else:
            self.executor.add_node(node)
        return node

    def _start_recorder_thread(self, recorder: SessionRecorder) -> None:
        self._recorder_thread = RecorderThread(recorder)

    def _flush_removed(self) -> None:
        serve_queued_events(self.executor)

    def _remove(self, name: str, node: Node) -> None:
        if name == "session_recorder":
            if self._recorder_thread is not None:
                self._recorder_thread.stop()
            self._recorder_thread = None
        else:
            self.executor.remove_node(node)

    def session_time_s(self) -> float:
        """Session time so far [s]: the simulated clock since the bag's start on a lockstep replay, else wall time."""
        player = self._player()
        if self.options.lockstep and player is not None:
            return max(0.0, (player.clock_ns - player.bag_start_ns) * 1e-9)
        return time.monotonic() - self._started_s

    def planned_duration_s(self) -> float:
        if self.options.duration_s is not None:
            return float(self.options.duration_s)
        player = self._player()
        if player is not None:
            if player.bag_end_ns is None:  # the player refuses a bag without readable messages
                raise RuntimeError("the bag player has no end time for its bag")
            if self.options.lockstep:
                return (player.bag_end_ns - player.bag_start_ns) * 1e-9 + self.options.settle_s
            length_s = (player.bag_end_ns - player.bag_start_ns) * 1e-9 / max(self.options.rate, 1e-9)
            return length_s + player.delay_s + self.options.settle_s
        return 8.0

    def run(self, progress: Callable[[float, float], None] | None = None, drain_timeout_s: float = 60.0) -> float:
        """Spin until the session is over; returns the wall seconds spun. See :meth:`run_lockstep` and
        :meth:`run_real_time`."""
        if self.options.lockstep:
            return self.run_lockstep(progress)
        return self.run_real_time(progress, drain_timeout_s)

    def run_lockstep(self, progress: Callable[[float, float], None] | None = None,
                     wall_timeout_s: float | None = None) -> float:
        """Spin until the player has played the bag and its tail on simulated time (or ``duration_s`` of
        it has passed); returns the wall seconds spun.

        ``wall_timeout_s`` (default 60 s plus 20 times the planned duration) only guards against a
        graph that stopped acknowledging; a session that hits it is cut short with a warning.
        """
        total_s = self.planned_duration_s()
        player = self._player()
        if player is None:
            raise RuntimeError("a lockstep session needs the graph's bag player")
        started = time.monotonic()
        deadline = started + (wall_timeout_s if wall_timeout_s is not None else 60.0 + 20.0 * total_s)
        next_progress = started
        limit_s = self.options.duration_s if self.options.duration_s is not None else math.inf
        while (self.context.ok() and not self.interrupted.is_set() and not player.finished.is_set()
               and self.session_time_s() < limit_s):
            if time.monotonic() > deadline:
                player.get_logger().warning(f"lockstep session cut short at {self.session_time_s():.2f} s of "
                                            f"{total_s:.2f} s: the graph stopped keeping up")
                break
            self.executor.spin_once(timeout_sec=0.01)
            if progress is not None and time.monotonic() >= next_progress:
                next_progress += 0.2
                progress(min(self.session_time_s(), total_s), total_s)
        player.stop()
        # What the last step's acknowledged outputs set off (a joint spec, an event) is delivered and recorded.
        self.spin_for(0.2)
        return time.monotonic() - started

    def run_real_time(self, progress: Callable[[float, float], None] | None = None,
                      drain_timeout_s: float = 60.0) -> float:
        """Spin until the planned duration has passed (wall time) and the graph has worked through
        its input; returns the seconds spun.

        On a busy machine the callbacks fall behind the player; stopping on the clock alone would
        cut off the end of the session, so with a bag the graph also waits (up to
        ``drain_timeout_s``) until the stiffness controller has taken every recorded hand pose,
        and then for ``settle_s`` more.
        """
        total_s = self.planned_duration_s()
        started = time.monotonic()
        next_progress = started
        # A full collection of the graph's start-up heap is a pause of 0.1 s: none while the session runs, and
        # none at its start either (the physics' wall clock is running: it would give up those steps).
        with start_up_heap_frozen(collect_first=False):
            while self.context.ok() and not self.interrupted.is_set():
                elapsed_s = time.monotonic() - started
                if elapsed_s >= total_s:
                    break
                self.executor.spin_once(timeout_sec=0.01)
                if progress is not None and time.monotonic() >= next_progress:
                    next_progress += 0.2
                    progress(min(elapsed_s, total_s), total_s)
            expected = self._expected_hand_poses()
            stiffness = self._stiffness()
            if expected and stiffness.hand_poses_received < expected and not self.interrupted.is_set():
                deadline = time.monotonic() + drain_timeout_s
                while self.context.ok() and stiffness.hand_poses_received < expected and time.monotonic() < deadline:
                    self.executor.spin_once(timeout_sec=0.01)
                self.spin_for(self.options.settle_s)
        return time.monotonic() - started

    def _expected_hand_poses(self) -> int:
        """How many hand poses the player sends in one pass (0 without a bag, or looping)."""
        player = self._player()
        if player is None or player.loop or self.options.duration_s is not None:
            return 0
        if self.options.bag is None:
            raise RuntimeError("the graph has a bag player but its options name no bag")
        from virdas_ros.bag.reader import BagReader

        topic = BagReader(self.options.bag).scan().topics.get("/hand/pose")
        return 0 if topic is None else int(topic.message_count)

    def spin_for(self, duration_s: float) -> None:
        """Spin for a stretch of wall time (used by fault tests between injected faults)."""
        deadline = time.monotonic() + duration_s
        while self.context.ok() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Spin until ``condition()`` holds or ``timeout_s`` of wall time has passed; returns whether
        it held. Fault tests inject a fault at a phase of the session, not at a wall time: on a busy
        machine the graph falls behind the player, and a wall time lands on another phase."""
        deadline = time.monotonic() + timeout_s
        while self.context.ok() and time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return condition()

    def restart(self, name: str) -> Node:
        """Destroy one node and start a fresh one with the same parameters (a crash and restart)."""
        old = self.nodes[name]
        parameters = {p.name: p.value for p in old.get_parameters(list(self._parameters[name]))}
        self._remove(name, old)
        self._flush_removed()
        old.destroy_node()
        return self._add(name, type(old), parameters)

    def close(self) -> None:
        """Stop the view's process and destroy the nodes in reverse order (the recorder last, so it finalizes
        its file)."""
        if self.view_process is not None:
            self.view_process.interrupt()  # it stops while the nodes here are destroyed
        for name in reversed(list(self.nodes)):
            node = self.nodes[name]
            self._remove(name, node)
        self._flush_removed()
        for node in reversed(list(self.nodes.values())):
            node.destroy_node()
        self.executor.shutdown()
        if self.view_process is not None:
            self.view_process.stop()
