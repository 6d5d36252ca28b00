"""Start the graph as separate processes, one per node, like a launch file (launch is not on PyPI).

Each node is its console script with ``--ros-args -p name:=value``; the processes share only
the ROS domain. ``stop()`` sends SIGINT, as Ctrl-C would, so that the recorder finalizes its file.
With ``simulated_time`` the session runs on the player's simulated clock in lockstep
(docs/simulated-time.md): every node gets ``use_sim_time``, the physics ``use_clock_lockstep`` and
the player ``lockstep``. ``kill(name)`` and ``restart(name)`` are the fault drills: SIGKILL one node, start it again with
the same (or changed) parameters. The physics node gets a checkpoint file in the log directory
unless one is given, so that a restarted physics goes on where the killed one was.
``start_echoed`` starts one node the same way with its output copied to the terminal instead of a log
file: the web view beside a composed graph (``virdas_ros/view/process.py``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TextIO

# In start order: the recorder first (it hears everything), the inputs last.
NODE_MODULES = {
    "session_recorder": "virdas_ros.nodes.session_recorder",
    "constraint_manager": "virdas_ros.nodes.constraint_manager",
    "stiffness_controller": "virdas_ros.nodes.stiffness_controller",
    "physics": "virdas_ros.nodes.physics",
    "web_view": "virdas_ros.nodes.web_view",
    "tracker_driver": "virdas_ros.nodes.tracker_driver",
    "glove_driver": "virdas_ros.nodes.glove_driver",
    "bag_player": "virdas_ros.nodes.bag_player",
}


# What each node needs, besides use_sim_time, to run a replay on simulated time.
SIMULATED_TIME: dict[str, dict[str, object]] = {
    "physics": {"use_clock_lockstep": True},
    "bag_player": {"lockstep": True},
}


def _value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def ros_args(parameters: dict[str, object]) -> list[str]:
    """``--ros-args -p k:=v ...`` for a parameter dictionary."""
    arguments = ["--ros-args"]
    for name, value in parameters.items():
        arguments += ["-p", f"{name}:={_value(value)}"]
    return arguments


def node_command(name: str, parameters: dict[str, object]) -> list[str]:
    """The command that runs node ``name`` (a key of ``NODE_MODULES``) with ``parameters``."""
    return [sys.executable, "-m", NODE_MODULES[name], *ros_args(parameters)]


def node_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a node process: ``env`` (default this process's) with Python's fault handler on.

    A node that does not stop when asked is sent SIGABRT (``stop_hung``), and the fault handler writes
    every thread's traceback to its output before it dies: where it hung, not only that it did.
    """
    environment = dict(os.environ if env is None else env)
    environment.setdefault("PYTHONFAULTHANDLER", "1")
    return environment


@dataclass
class NodeProcess:
    name: str
    process: subprocess.Popen
    log_path: Path

    def log_excerpt(self, characters: int = 2000) -> str:
        """The end of the node's log; for a node aborted by ``stop_hung``, its threads' tracebacks
        instead (the fault handler writes them before a long list of extension modules)."""
        return log_excerpt(self.log_path.read_text(errors="replace"), characters)


def log_excerpt(log: str, characters: int = 2000) -> str:
    """The end of a node's log, or from Python's fault-handler dump on when the log has one."""
    dump_at = log.rfind("Fatal Python error")
    if dump_at < 0:
        return log[-characters:]
    dump = log[dump_at:]
    modules_at = dump.find("\nExtension modules:")
    if modules_at >= 0:
        dump = dump[:modules_at]
    return dump[:max(characters, 6000)]


class ProcessGraph:
    """The graph of a session, one process per node, started in dependency order."""

    def __init__(self, parameters: dict[str, dict[str, object]], log_dir: Path, env: dict[str, str] | None = None,
                 simulated_time: bool = False):
        if simulated_time:
            parameters = {name: {**SIMULATED_TIME.get(name, {}), "use_sim_time": True, **values}
                          for name, values in parameters.items()}
        self.parameters = parameters
        self.log_dir = Path(log_dir)
        self.env = node_environment(env)
        self.processes: list[NodeProcess] = []

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if "physics" in self.parameters:
            self.parameters["physics"] = {"checkpoint_file": str(self.log_dir / "physics.checkpoint.json"),
                                          **self.parameters["physics"]}
        for name in NODE_MODULES:
            if name in self.parameters:
                self.processes.append(self._launch(name))

    def _launch(self, name: str) -> NodeProcess:
        log_path = self.log_dir / f"{name}.log"
        log = open(log_path, "a", encoding="utf-8")  # noqa: SIM115 - closed with the process
        process = subprocess.Popen(node_command(name, self.parameters[name]), env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()  # the child has its own copy of the descriptor
        return NodeProcess(name, process, log_path)

    def node(self, name: str) -> NodeProcess:
        for node in self.processes:
            if node.name == name:
                return node
        raise KeyError(f"no node {name!r} in this graph; nodes: {', '.join(p.name for p in self.processes)}")

    def kill(self, name: str) -> int:
        """SIGKILL one node (a crash: no clean-up runs) and reap it; its exit code (-9)."""
        node = self.node(name)
        node.process.kill()
        return node.process.wait()

    def restart(self, name: str, **overrides: object) -> NodeProcess:
        """Start a node again (killing it first if it still runs), with its parameters updated by ``overrides``."""
        old = self.node(name)
        if old.process.poll() is None:
            self.kill(name)
        self.parameters[name] = {**self.parameters[name], **overrides}
        new = self._launch(name)
        self.processes[self.processes.index(old)] = new
        return new

    def poll(self) -> dict[str, int | None]:
        return {p.name: p.process.poll() for p in self.processes}

    def stop(self, timeout_s: float = 15.0) -> dict[str, int | None]:
        """SIGINT every node (the recorder last), wait, then abort what is left (its log gets the
        tracebacks of its threads, exit code -6); exit codes by node."""
        for node in reversed(self.processes):
            if node.name != "session_recorder" and node.process.poll() is None:
                node.process.send_signal(signal.SIGINT)
        for node in self.processes:
            if node.name != "session_recorder":
                self._wait(node, timeout_s)
        for node in self.processes:
            if node.name == "session_recorder" and node.process.poll() is None:
                node.process.send_signal(signal.SIGINT)
                self._wait(node, timeout_s)
        return self.poll()

    @staticmethod
    def _wait(node: NodeProcess, timeout_s: float) -> None:
        wait_or_abort(node.process, timeout_s)


def interrupt(process: subprocess.Popen) -> None:
    """SIGINT, as Ctrl-C would, unless the process has ended."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)


def wait_or_abort(process: subprocess.Popen, timeout_s: float) -> int:
    """Wait up to ``timeout_s`` for a process asked to stop, then end it with ``stop_hung``; its exit code."""
    try:
        return process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return stop_hung(process)


def stop_hung(process: subprocess.Popen, dump_timeout_s: float = 5.0) -> int:
    """End a process that did not stop when asked: SIGABRT first (with PYTHONFAULTHANDLER set, Python
    writes every thread's traceback to stderr), SIGKILL if that does not end it; its exit code."""
    process.send_signal(signal.SIGABRT)
    try:
        return process.wait(timeout=dump_timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()


class EchoedOutput:
    """Copies a child's output (a text pipe), line by line, to a stream (default: this process's
    ``sys.stderr`` at the time of each line, the terminal of a session) from a thread of its own, and
    keeps the last ``keep`` lines. ``on_line`` is called with each line (from that thread)."""

    def __init__(self, pipe: IO[str], stream: TextIO | None = None, keep: int = 2000,
                 on_line: Callable[[str], None] | None = None) -> None:
        self.pipe, self.stream, self.on_line = pipe, stream, on_line
        self.lines: deque[str] = deque(maxlen=keep)
        self._thread = threading.Thread(target=self._copy, name="echoed_output", daemon=True)
        self._thread.start()

    def _copy(self) -> None:
        with self.pipe:
            for line in self.pipe:
                self.lines.append(line.rstrip("\n"))
                stream = self.stream or sys.stderr
                try:
                    stream.write(line)
                    stream.flush()
                except (OSError, ValueError):  # the stream was closed: keep the lines only
                    pass
                if self.on_line is not None:
                    self.on_line(line)

    def join(self, timeout_s: float = 5.0) -> None:
        """Wait until the child's end of the pipe is closed (it exited) and every line is copied."""
        self._thread.join(timeout=timeout_s)


def start_echoed(name: str, parameters: dict[str, object], env: dict[str, str] | None = None,
                 stream: TextIO | None = None,
                 on_line: Callable[[str], None] | None = None) -> tuple[subprocess.Popen, EchoedOutput]:
    """Start node ``name`` as ``ProcessGraph`` does, its output (stdout and stderr, unbuffered) copied to
    ``stream`` (default the terminal, see :class:`EchoedOutput`) instead of a log file; rcl still writes
    the node's log to the ROS log directory as any node's."""
    environment = node_environment(env)
    environment.setdefault("PYTHONUNBUFFERED", "1")  # each line as it is written, not when a buffer fills
    if (stream or sys.stderr).isatty():
        environment.setdefault("RCUTILS_COLORIZED_OUTPUT", "1")  # as if it wrote to the terminal itself
    process = subprocess.Popen(node_command(name, parameters), env=environment, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True, errors="replace",
                               bufsize=1)
    assert process.stdout is not None  # stdout=PIPE
    return process, EchoedOutput(process.stdout, stream, on_line=on_line)
