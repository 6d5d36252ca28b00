"""Counting every publication of a node process, for the soak (bench/soak.py) and its tests.

Run a node through this script instead of ``python -m``::

    VIRDAS_PUBLICATION_COUNTS_DIR=counts python bench/publication_counts.py -m virdas_ros.nodes.physics --ros-args ...
    VIRDAS_PUBLICATION_COUNTS_DIR=counts python bench/publication_counts.py my_node.py --ros-args ...

It counts what the process's publishers publish, from before the node is built until it is
destroyed, and writes the counts to that directory when the node stops (also after SIGINT or
SIGTERM, and when the teardown watchdog ends the process), one file per process,
``<node name>-<pid>.json``, through ``virdas_ros.ros.node_main.RUN_HOOKS``. The soak compares them
with what the recorder recorded.
"""

from __future__ import annotations

import json
import os
import runpy
import sys
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.publisher import Publisher

PUBLICATION_COUNTS_ENV = "VIRDAS_PUBLICATION_COUNTS_DIR"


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
        # publisher -> [topic, count, first publish [ns], last publish [ns], count when built, node name]
        self._by_publisher: dict[Publisher, list] = {}
        self._originals: tuple | None = None

    def _entry(self, publisher: Publisher) -> list:
        entry = self._by_publisher.get(publisher)
        if entry is None:
            entry = self._by_publisher[publisher] = [publisher.topic_name, 0, None, None, None, None]
        return entry

    def __enter__(self) -> PublicationCounter:
        publish, create_publisher = self._originals = (Publisher.publish, Node.create_publisher)
        entry_of = self._entry

        def counted_publish(publisher: Publisher, message) -> None:
            publish(publisher, message)
            now_ns = time.time_ns()  # after the call: a publish that raised did not publish
            entry = entry_of(publisher)
            entry[1] += 1
            entry[3] = now_ns
            if entry[2] is None:
                entry[2] = now_ns

        def counted_create_publisher(node: Node, *args, **kwargs) -> Publisher:
            publisher = create_publisher(node, *args, **kwargs)
            entry_of(publisher)[5] = node.get_name()  # a process may hold more than one node
            return publisher

        Publisher.publish = counted_publish
        Node.create_publisher = counted_create_publisher
        return self

    def __exit__(self, *exc_info) -> None:
        if self._originals is not None:
            Publisher.publish, Node.create_publisher = self._originals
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
        None], how many it had published when the node was built (None if not marked), and its node's name."""
        return [{"topic": topic, "count": count, "first_ns": first_ns, "last_ns": last_ns, "count_when_built": built,
                 "node_name": node_name}
                for topic, count, first_ns, last_ns, built, node_name in self._by_publisher.values()]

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


def main(argv: list[str]) -> None:
    """``[-m] MODULE_OR_SCRIPT [node arguments]``: run it as ``__main__`` with the counter active."""
    if not argv or argv[0] in ("-h", "--help") or (argv[0] == "-m" and len(argv) < 2):
        raise SystemExit(f"usage: {PUBLICATION_COUNTS_ENV}=DIR python bench/publication_counts.py "
                         "[-m MODULE | SCRIPT] [node arguments]")
    directory = os.environ.get(PUBLICATION_COUNTS_ENV)
    if not directory:
        raise SystemExit(f"bench/publication_counts.py: set {PUBLICATION_COUNTS_ENV} to the directory for the counts")
    from virdas_ros.ros.node_main import RUN_HOOKS

    counter = PublicationCounter().__enter__()
    RUN_HOOKS.built.append(lambda node: counter.mark_built())

    def write(node_name: str) -> None:
        counter.__exit__(None, None, None)
        counter.write(directory, node_name)
    RUN_HOOKS.finished.append(write)
    if argv[0] == "-m":
        sys.argv = [argv[1], *argv[2:]]
        runpy.run_module(argv[1], run_name="__main__", alter_sys=True)
    else:
        sys.argv = list(argv)
        runpy.run_path(argv[0], run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
