"""The web view of a composed session as a process of its own.

``virdas run --view`` runs the session's nodes on one executor in one process; the view (viser's
server threads, the view node's callbacks and its push thread) would share that process's GIL with the
physics. Here it is ``python -m virdas_ros.nodes.web_view --ros-args ...`` on the session's ROS domain
and DDS profile, started as ``ProcessGraph`` starts a node (``virdas_ros/session/launch.py``), its output
copied to the session's terminal, stopped with SIGINT when the session ends.
"""

from __future__ import annotations

import os
import re
import subprocess
import threading
import time
from collections.abc import Callable
from typing import TextIO

from virdas_ros.core.errors import InputError, VirdasError
from virdas_ros.session.launch import interrupt, start_echoed, wait_or_abort
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS,
    GLOVE_GRASP,
    GLOVE_JOINT_STATES,
    HAND_POSE,
    HAND_WRENCH,
    JOINT_SPECS,
    PART_CONTACTS,
    PART_STATES,
    STIFFNESS_STATE,
)

# The view node's start line: "web view of <scene> at http://host:port/ ..." (then the virtual hand's or
# Foxglove's note); ANSI colours where the terminal has them.
URL_LINE = re.compile(r"web view of .+? at (https?://[^\s;\x1b]+)")
# Its stop line: "web view stopped: N frames pushed, M failed[, K hand poses published]".
STOP_LINE = re.compile(r"web view stopped: (\d+) frames pushed, (\d+) failed(?:, (\d+) hand poses published)?")
# What the view node publishes with virtual_hand (the hand and glove driver) and what it subscribes to.
HAND_TOPICS = (HAND_POSE, GLOVE_JOINT_STATES, GLOVE_GRASP)
VIEWED_TOPICS = (PART_STATES, PART_CONTACTS, HAND_POSE, HAND_WRENCH, STIFFNESS_STATE, JOINT_SPECS, ASSEMBLY_EVENTS)
START_TIMEOUT_S = 60.0


class ViewProcess:
    """Starts the web view node with ``parameters`` (docs/web-view.md) on ROS domain ``domain_id``.

    ``env``: the environment (default this process's, which holds the graph's DDS profile once
    ``use_graph_dds_profile`` has run). ``stream``: where its output goes (default the terminal).
    """

    def __init__(self, parameters: dict[str, object], domain_id: int, env: dict[str, str] | None = None,
                 stream: TextIO | None = None) -> None:
        self.parameters = dict(parameters)
        environment = dict(os.environ if env is None else env)
        environment["ROS_DOMAIN_ID"] = str(domain_id)
        self.url: str | None = None
        self._interrupted = False
        self._serving = threading.Event()
        self.process, self.output = start_echoed("web_view", self.parameters, environment, stream, self._on_line)

    def _on_line(self, line: str) -> None:
        match = URL_LINE.search(line)
        if match and self.url is None:
            self.url = match.group(1)
            self._serving.set()

    @property
    def published_topics(self) -> tuple[str, ...]:
        """What the view publishes: the hand and glove topics with the virtual hand, else nothing."""
        return HAND_TOPICS if self.parameters.get("virtual_hand") else ()

    @property
    def subscribed_topics(self) -> tuple[str, ...]:
        return VIEWED_TOPICS

    def wait_until_serving(self, spin: Callable[[], None] | None = None, timeout_s: float = START_TIMEOUT_S) -> str:
        """Wait (calling ``spin`` meanwhile, e.g. the graph's executor) until the view serves its page; its URL.

        A view that exits first (a bad parameter, a port it cannot take) raises InputError with its
        last line; one that does not serve within ``timeout_s`` is stopped and raises VirdasError.
        """
        deadline = time.monotonic() + timeout_s
        while not self._serving.is_set():
            if self.process.poll() is not None:
                self.output.join()
                if self._serving.is_set():
                    break
                lines = [line for line in self.output.lines if line.strip()]
                reason = lines[-1].removeprefix("error: ") if lines else f"exit code {self.process.returncode}"
                raise InputError(f"the web view did not start: {reason}")
            if time.monotonic() > deadline:
                self.stop()
                raise VirdasError(f"the web view did not serve its page within {timeout_s:g} s")
            if spin is not None:
                spin()
            else:
                self._serving.wait(0.05)
        assert self.url is not None
        return self.url

    def _stop_line(self) -> re.Match[str] | None:
        for line in reversed(self.output.lines):
            match = STOP_LINE.search(line)
            if match:
                return match
        return None

    @property
    def frames_pushed(self) -> tuple[int, int] | None:
        """(frames pushed, failed pushes) from the view's stop line, once it has stopped; else None."""
        match = self._stop_line()
        return None if match is None else (int(match.group(1)), int(match.group(2)))

    @property
    def hand_published(self) -> int | None:
        """How many poses the virtual hand published, from the view's stop line; None before it or without the hand."""
        match = self._stop_line()
        return None if match is None or match.group(3) is None else int(match.group(3))

    def interrupt(self) -> None:
        """Ask the view to stop (SIGINT, as Ctrl-C would); :meth:`stop` waits for it."""
        if not self._interrupted:
            self._interrupted = True
            interrupt(self.process)

    def stop(self, timeout_s: float = 15.0) -> int | None:
        """SIGINT (unless it was sent or the view has ended), wait, abort it if it hangs (``stop_hung``);
        its exit code. Every line of its output has been copied when this returns."""
        self.interrupt()
        code: int | None
        try:
            code = wait_or_abort(self.process, timeout_s)
        except subprocess.SubprocessError:
            code = self.process.poll()
        self.output.join()
        return code
