"""The Jazzy entry-point idiom shared by every node's main()."""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from virdas_ros.core.errors import VirdasError
from virdas_ros.ros.dds_profile import use_graph_dds_profile
from virdas_ros.ros.executors import NODE_PROCESS_EXECUTOR, make_executor, needs_message_info

# How long rclpy's and Fast DDS's teardown of a stopped node may take before the process ends without
# it. Seen: one stop in seven of a six-node graph on a loaded 2-core machine hung for good in rclpy's
# Node.destroy_node (destroy_when_not_in_use), after the node's own clean-up had run.
TEARDOWN_TIMEOUT_S = 8.0
# The same limit when rclpy's teardown holds the GIL (the watchdog thread cannot run then), enforced
# by a native timer (virdas_ros.ros.gil_free_exit) a little later; below the launcher's 15 s stop.
GIL_FREE_TEARDOWN_TIMEOUT_S = 11.0
# The longest a spinning node waits before it checks whether its context was shut down [s].
SPIN_RECHECK_S = 0.5


@dataclass
class RunHooks:
    """Callbacks of every :func:`run_node` in this process, for tools that wrap a node (e.g. the
    soak's publication counter, bench/publication_counts.py): ``built`` runs with the node once it
    is built, before it spins; ``finished`` with the node's name once it is destroyed, also after a
    signal and when the teardown watchdog ends the process."""

    built: list[Callable[[Node], None]] = field(default_factory=list)
    finished: list[Callable[[str], None]] = field(default_factory=list)


RUN_HOOKS = RunHooks()


@contextmanager
def start_up_heap_frozen(collect_first: bool = True) -> Iterator[None]:
    """While a node or a graph runs, leave what was alive when it started out of Python's cyclic
    collections: they scan only what the running session allocates.

    A node process's start-up heap (rclpy, numpy, scipy, PyBullet's bindings, the scene and its meshes) is
    large, and a full collection that scans it stops the process for 60 to 190 ms (``gc.callbacks`` in
    the physics and the stiffness controller processes of bench/graph_latency.py): the largest latencies
    the benchmark measured were those pauses. Objects frozen here are still freed by reference counting;
    ``gc.unfreeze`` at the end hands them back to the collector. ``collect_first``: collect the garbage
    first (one such pause, before anything runs), rather than keep it frozen with the rest until the end.
    """
    if collect_first:
        gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _quiet_sigint() -> None:
    """Let SIGINT reach rclpy's handler (which shuts the context down) without a KeyboardInterrupt."""
    try:
        signal.signal(signal.SIGINT, lambda signum, frame: None)
    except ValueError:  # not the main thread: leave the signals as they are
        pass


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init rclpy with ``args`` (``--ros-args`` included), spin the node, shut down cleanly.

    A VirdasError raised while the node is built (a bad parameter, an unreadable
    scene) is printed as one line and gives exit code 2 instead of a traceback.
    A signal that shuts rclpy down while the executor builds its wait set (rclpy raises
    RCLError "the given context is not valid") is a clean stop too, not a traceback and exit 1.

    :data:`RUN_HOOKS` are called once the node is built and once it is destroyed (after a signal too).

    SIGINT (Ctrl-C) stops the node as SIGTERM does: rclpy shuts the context down and spinning ends
    after the callback in progress. Python's KeyboardInterrupt would be raised wherever the main
    thread is, e.g. inside rclpy's conversion of a message being taken, which then fails as a
    RuntimeError and the node exits 1 on a plain Ctrl-C (seen one stop in four with six nodes
    exchanging messages), or between a message's publication and its count.
    """
    _quiet_sigint()  # before rclpy.init: rclpy's own handler chains to this one
    use_graph_dds_profile()  # before rclpy.init: Fast DDS reads its profile once, at the first participant
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    try:
        node = make_node()
        for built in RUN_HOOKS.built:
            built(node)
        executor = make_executor(message_info=needs_message_info(node), default=NODE_PROCESS_EXECUTOR)
        executor.add_node(node)
        try:
            # Not executor.spin(), whose wait has no timeout: SIGINT wakes the executor through a guard
            # condition and shuts the context down from rclpy's signal thread, and a wake-up that comes
            # before the shutdown leaves the executor waiting again. An idle node (every node of a replay
            # once its clock has stopped) then never ended: seen as a node aborted 15 s after Ctrl-C,
            # inside its spin. The context is checked again at least every SPIN_RECHECK_S.
            with start_up_heap_frozen():
                while executor.context.ok():
                    executor.spin_once(timeout_sec=SPIN_RECHECK_S)
        finally:
            executor.remove_node(node)
            executor.shutdown()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():  # a real error, not the shutdown race
            raise
    except VirdasError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    finally:
        node_name = node.get_fully_qualified_name() if node is not None else ""

        def finished() -> None:
            if node is not None:  # after destroy_node: what it did on the way out is included
                for hook in RUN_HOOKS.finished:
                    hook(node_name)

        watchdog = _TeardownWatchdog(TEARDOWN_TIMEOUT_S, node_name or "node", finished)
        try:
            with _exit_timer_in_rclpy_teardown(GIL_FREE_TEARDOWN_TIMEOUT_S, node_name or "node") as rclpy_teardown:
                if node is not None:
                    node.destroy_node()
                with rclpy_teardown():
                    rclpy.try_shutdown()
        finally:
            if watchdog.cancel():
                finished()
    return 0


@contextmanager
def _exit_timer_in_rclpy_teardown(timeout_s: float, name: str) -> Iterator[Callable]:
    """While rclpy's own Node.destroy_node runs (reached through the node's, after its own clean-up)
    and in the ``rclpy_teardown()`` blocks of the caller, a native exit timer of ``timeout_s`` is
    armed: a teardown that hangs holding the GIL ends the process with exit code 0 and a warning."""
    message = (f"[WARN] [{name.lstrip('/')}]: the node's rclpy/DDS teardown did not finish within {timeout_s:g} s "
               "and held Python's lock; exiting without it")

    @contextmanager
    def rclpy_teardown() -> Iterator[None]:
        # imported here: numba's import (0.7 s) would delay the start of the nodes that do not use it
        from virdas_ros.ros import gil_free_exit

        timer = gil_free_exit.ExitTimer(timeout_s, message)
        try:
            yield
        finally:
            timer.cancel()

    rclpy_destroy_node = Node.destroy_node

    def destroy_node(self) -> None:
        with rclpy_teardown():
            rclpy_destroy_node(self)

    Node.destroy_node = destroy_node  # type: ignore[method-assign]
    try:
        yield rclpy_teardown
    finally:
        Node.destroy_node = rclpy_destroy_node  # type: ignore[method-assign]


def _in_rclpy_teardown(frame) -> bool:
    """Whether a thread's stack is inside rclpy's own Node.destroy_node or shutdown (not a node's clean-up)."""
    while frame is not None:
        code = frame.f_code
        if "rclpy" in Path(code.co_filename).parts and code.co_name in ("destroy_node", "try_shutdown", "shutdown"):
            return True
        frame = frame.f_back
    return False


class _TeardownWatchdog:
    """Ends the process (exit code 0, with a warning) if rclpy's teardown of the node hangs for
    ``timeout_s``. The node's own clean-up (a recorder's file, the physics' engine, the experience
    table) runs first in its ``destroy_node`` and is never cut short: the watchdog fires only while the
    main thread is inside rclpy's Node.destroy_node or shutdown, else it waits on. A node that has
    stopped must not keep a launcher or a test waiting for its DDS participant. ``on_timeout`` runs
    first (the run hooks' ``finished``)."""

    def __init__(self, timeout_s: float, name: str, on_timeout: Callable[[], None]):
        self._lock = threading.Lock()
        self._done = False
        self._name = name
        self._on_timeout = on_timeout
        self._main_ident = threading.get_ident()
        self._timeout_s = timeout_s
        self._arm()

    def _arm(self) -> None:
        self._timer = threading.Timer(self._timeout_s, self._expire, args=(self._timeout_s,))
        self._timer.daemon = True
        self._timer.start()

    def cancel(self) -> bool:
        """Stop the watchdog; False when it has already fired (its process is ending)."""
        with self._lock:
            if self._done:
                return False
            self._done = True
        self._timer.cancel()
        return True

    def _expire(self, timeout_s: float) -> None:
        with self._lock:
            if self._done:
                return
            if not _in_rclpy_teardown(sys._current_frames().get(self._main_ident)):
                self._arm()  # still in the node's own clean-up: that is never cut short
                return
            self._done = True
        print(f"[WARN] [{time.time():.9f}] [{self._name.lstrip('/')}]: the node's rclpy/DDS teardown did not finish "
              f"within {timeout_s:g} s after its own clean-up; exiting without it", file=sys.stderr, flush=True)
        try:
            self._on_timeout()
        finally:
            os._exit(0)
