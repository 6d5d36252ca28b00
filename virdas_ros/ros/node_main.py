"""The Jazzy entry-point idiom shared by every node's main()."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.publisher import Publisher

from virdas_ros.core.errors import VirdasError
from virdas_ros.ros.dds_profile import use_graph_dds_profile
from virdas_ros.ros.executors import make_executor, needs_message_info

# A directory: when set, run_node counts what the node's publishers publish and writes the
# counts there at shutdown (also after SIGINT or SIGTERM), one file per process,
# ``<node name>-<pid>.json``. bench/soak.py compares them with what the recorder recorded.
PUBLICATION_COUNTS_ENV = "VIRDAS_PUBLICATION_COUNTS_DIR"
# How long rclpy's and Fast DDS's teardown of a stopped node may take before the process ends without
# it. Seen: one stop in seven of a six-node graph on a loaded 2-core machine hung for good in rclpy's
# Node.destroy_node (destroy_when_not_in_use), after the node's own clean-up had run.
TEARDOWN_TIMEOUT_S = 8.0


class PublicationCounter:
    """Counts, per publisher, the successful ``Publisher.publish`` calls made in this process while active.

    A context manager that wraps ``Node.create_publisher`` and ``Publisher.publish`` (the classes,
    so that what happens while the node is built counts too: the ``/parameter_events`` messages
    of its parameter declarations, and the first messages of every publisher, whose DDS
    sequence numbers start at 1). A publisher that never publishes is listed with 0.
    :meth:`mark_built` notes how many each had published when the node was built (before it
    spins). Publications made by rcl itself (``/rosout``) are not Python calls and are not
    counted. Topics are the resolved names (after remapping).
    """

    def __init__(self) -> None:
        # publisher -> [topic, count, first publish [ns], last publish [ns], count when built]
        self._by_publisher: dict[Publisher, list] = {}
        self._originals: tuple | None = None

    def _entry(self, publisher: Publisher) -> list:
        entry = self._by_publisher.get(publisher)
        if entry is None:
            entry = self._by_publisher[publisher] = [publisher.topic_name, 0, None, None, None]
        return entry

    def __enter__(self) -> PublicationCounter:
        publish, create_publisher = self._originals = (Publisher.publish, Node.create_publisher)
        entry_of = self._entry

        def counted_publish(self: Publisher, msg: Any) -> None:
            publish(self, msg)
            now_ns = time.time_ns()  # after the call: a publish that raised did not publish
            entry = entry_of(self)
            entry[1] += 1
            entry[3] = now_ns
            if entry[2] is None:
                entry[2] = now_ns

        def counted_create_publisher(self: Node, *args: Any, **kwargs: Any) -> Publisher:
            publisher = create_publisher(self, *args, **kwargs)
            entry_of(publisher)
            return publisher

        # rclpy's classes patched on purpose: every publisher of the process, whoever made it, is counted.
        Publisher.publish = counted_publish  # type: ignore[method-assign]
        Node.create_publisher = counted_create_publisher  # type: ignore[method-assign]
        return self

    def __exit__(self, *exc_info) -> None:
        if self._originals is not None:
            Publisher.publish, Node.create_publisher = self._originals  # type: ignore[method-assign]
            self._originals = None

    def mark_built(self) -> None:
        """Note each publisher's count now (the node is built and about to spin)."""
        for entry in self._by_publisher.values():
            entry[4] = entry[1]

    @property
    def counts(self) -> dict[str, int]:
        """Messages published per topic (the publishers of one topic summed)."""
        totals: dict[str, int] = {}
        for topic, count, *_ in self._by_publisher.values():
            totals[topic] = totals.get(topic, 0) + count
        return dict(sorted(totals.items()))

    @property
    def publishers(self) -> list[dict[str, object]]:
        """One entry per publisher: topic, count, first and last publish time [ns since the epoch, or
        None], and how many it had published when the node was built (None if not marked)."""
        return [{"topic": topic, "count": count, "first_ns": first_ns, "last_ns": last_ns, "count_when_built": built}
                for topic, count, first_ns, last_ns, built in self._by_publisher.values()]

    def write(self, directory: str | Path, node_name: str) -> Path:
        """Write ``{"node", "pid", "topics": {topic: count}, "publishers": [...]}`` to ``directory/<node>-<pid>.json``
        (atomically: a reader never sees half a file) and return its path."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        stem = node_name.strip("/").replace("/", ".") or "node"
        path = directory / f"{stem}-{os.getpid()}.json"
        partial = directory / f".{path.name}.partial"
        document = {"node": node_name, "pid": os.getpid(), "topics": self.counts, "publishers": self.publishers}
        partial.write_text(json.dumps(document, indent=1), encoding="utf-8")
        os.replace(partial, path)
        return path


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

    With ``VIRDAS_PUBLICATION_COUNTS_DIR`` set, every publication is counted (from before the
    node is built until it is destroyed) and the counts are written there at shutdown, after a
    signal too (see :class:`PublicationCounter`).

    SIGINT (Ctrl-C) stops the node as SIGTERM does: rclpy shuts the context down and spinning ends
    after the callback in progress. Python's KeyboardInterrupt would be raised wherever the main
    thread is, e.g. inside rclpy's conversion of a message being taken, which then fails as a
    RuntimeError and the node exits 1 on a plain Ctrl-C (seen one stop in four with six nodes
    exchanging messages), or between a message's publication and its count.
    """
    counts_directory = os.environ.get(PUBLICATION_COUNTS_ENV)
    counter = PublicationCounter() if counts_directory else None
    _quiet_sigint()  # before rclpy.init: rclpy's own handler chains to this one
    use_graph_dds_profile()  # before rclpy.init: Fast DDS reads its profile once, at the first participant
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    try:
        if counter is not None:
            counter.__enter__()
        node = make_node()
        if counter is not None:
            counter.mark_built()
        executor = make_executor(message_info=needs_message_info(node))
        executor.add_node(node)
        try:
            executor.spin()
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

        def write_counts() -> None:
            if counter is not None and counts_directory:
                counter.__exit__(None, None, None)
                if node is not None:  # after destroy_node: whatever it published on the way out counts
                    counter.write(counts_directory, node_name)

        watchdog = _TeardownWatchdog(TEARDOWN_TIMEOUT_S, node_name or "node", write_counts)
        try:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            if watchdog.cancel():
                write_counts()
    return 0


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
    first (the publication counts)."""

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
