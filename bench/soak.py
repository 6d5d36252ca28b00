"""Soak: the graph one process per node, the tracker at 1 kHz, every topic recorded; messages lost, memory, CPU.

Usage (the documented run, 10 minutes, plus about a minute of start-up, shut-down and read-back)::

    .venv/bin/python bench/soak.py --minutes 10        # the report: bench/soak_report.md
    .venv/bin/python bench/soak.py --minutes 1         # a smoke run (add --out-dir /tmp/soak: it
                                                       # would overwrite the committed report)
    .venv/bin/python bench/soak.py --report-only       # the report again from bench/soak_results.json

It writes ``bench/soak_report.md`` (tables), ``bench/soak_results.json`` (every figure, the raw
samples included), ``bench/soak_rss.png`` and ``bench/soak_cpu.png`` (``--out-dir`` elsewhere).

What it runs, on a private ROS domain (``free_domain_id``, discovery LOCALHOST), each node its own
process (``python -m virdas_ros.nodes.<node> --ros-args -p ...``), started in this order:
the session recorder (``all:=true``), the constraint manager, the stiffness controller and the
physics on ``scenes/peg_in_hole.yaml``, the synthetic glove driver (closes at 1 s, stays closed)
and the synthetic tracker driver at ``rate_hz:=1000`` (from the peg's centre of mass, a 20 mm
lift over 3 s, a hold, and again every 6 s: the hand grasps the peg and lifts it again and again).

Counting:

- *published*: every node process runs through ``bench/publication_counts.py``, which counts each
  publisher's successful ``publish`` calls from before the node is built and writes them to
  ``VIRDAS_PUBLICATION_COUNTS_DIR`` at shutdown (after SIGINT too);
- *recorded*: the recording read back with ``BagReader``. The recorder writes each message's DDS
  publication sequence number (1, 2, ... per publisher) as its MCAP sequence, so each
  publisher's messages are known by number. Topics with several publishers (``/assembly/events``,
  ``/parameter_events``, ``/rosout``) are split by the node named in the message;
- start-up: the recorder starts first, but a node's publisher exists (and may publish) before
  the recorder has discovered it and subscribed. Counting starts at the first recorded sequence
  number of each publisher: the ``first - 1`` messages before it were published before the
  recorder's subscription matched and are reported as *before subscription*, not as lost
  (the report shows how long after the recorder subscribed the first recorded one was
  published). A publisher with no recorded message at all counts as lost unless its last
  publication preceded the recorder's subscription to that topic (from the recorder's log);
- *lost* = published - before subscription - recorded (distinct sequence numbers), per publisher
  and per topic; *gaps* are the missing numbers between a publisher's first and last recorded
  one, *tail* what it published after its last recorded one. ``/rosout`` is published by rcl,
  not through rclpy's ``publish``, so only its gaps can be counted.

Stopping: SIGINT to the drivers, then to the other nodes (each waited for), then, once the
recorder has gone idle (its CPU time stands still: it has written what it had), SIGINT to the
recorder, which finalizes the file.

Memory and CPU: every second, each node process's RSS and CPU (psutil ``cpu_percent``, percent of
one core) and the whole machine's CPU; the RSS slope is a least-squares line over the second half
of the run [MB/min].
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPOSITORY = Path(__file__).resolve().parents[1]
if str(REPOSITORY) not in sys.path:
    sys.path.insert(0, str(REPOSITORY))  # run as a script from anywhere
if str(REPOSITORY / "bench") not in sys.path:
    sys.path.insert(0, str(REPOSITORY / "bench"))  # its sibling, publication_counts.py

from virdas_ros.session.launch import stop_hung  # noqa: E402 - after the path is set
from virdas_ros.report import tables  # noqa: E402
from virdas_ros.ros.names import EVENT_KIND_NAMES  # noqa: E402

from publication_counts import PUBLICATION_COUNTS_ENV as COUNTS_ENV  # noqa: E402

SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
COUNTING_RUNNER = REPOSITORY / "bench" / "publication_counts.py"  # runs a node with its publications counted
OUT_DIR = REPOSITORY / "bench"
TRACKER_RATE_HZ = 1000.0
SAMPLE_PERIOD_S = 1.0
RECORDER = "session_recorder"
# Topics the recorder must have subscribed to before the run is measured (every publisher of
# the graph exists once its node is built; /clock has none: the physics runs on wall time).
EXPECTED_TOPICS = (
    "/hand/pose", "/glove/joint_states", "/glove/grasp", "/assembly/joint_specs", "/assembly/events",
    "/assembly/stiffness", "/hand/wrench", "/parts/states", "/parts/contacts", "/visualization/markers",
    "/parameter_events", "/rosout",
)
# Topics several nodes publish on: the message names its node (field, type).
MULTI_PUBLISHER_TOPICS = {
    "/assembly/events": ("source", "virdas_msgs/msg/AssemblyEvent"),
    "/parameter_events": ("node", "rcl_interfaces/msg/ParameterEvent"),
    "/rosout": ("name", "rcl_interfaces/msg/Log"),
}
UNCOUNTED_TOPICS = ("/rosout",)  # published by rcl in C: no publication counter
READER_DEPTH = 10000  # virdas_ros.bag.qos.recording_qos: the recorder's history per topic
WRITER_DEPTH = 1000   # virdas_ros.ros.topics.STREAM_QOS: the streams' publisher history


def node_table(work: Path, tracker_rate_hz: float = TRACKER_RATE_HZ) -> list[tuple[str, dict[str, object]]]:
    """(node, parameters) in start order, the recorder first."""
    scene = str(SCENE)
    return [
        (RECORDER, {"all": True, "output": str(work / "soak.mcap")}),
        ("constraint_manager", {"scene": scene}),
        ("stiffness_controller", {"scene": scene, "experience_table": str(work / "experience.json")}),
        ("physics", {"scene": scene}),
        # The peg stands with its centre of mass at (50, 0, 15) mm: the hand starts there, lifts it
        # 20 mm over 3 s, holds it, and every 6 s (looped) starts again from the bottom.
        ("tracker_driver", {"source": "synthetic", "rate_hz": float(tracker_rate_hz), "motion": "approach_insert",
                            "start_m": [0.05, 0.0, 0.015], "end_m": [0.05, 0.0, 0.035], "move_start_s": 0.5,
                            "move_duration_s": 3.0, "duration_s": 6.0, "loop": True}),
        # Last: by its grasp (1 s after it starts) the controller has hand poses and part states.
        ("glove_driver", {"source": "synthetic", "grasp_time_s": 1.0, "release_time_s": 1.0e7,
                          "duration_s": 1.0e7 + 1.0}),
    ]


# Each node is started once the one before it is up: its first topic is heard by the recorder.
READY_TOPIC = {"constraint_manager": "/assembly/joint_specs", "stiffness_controller": "/hand/wrench",
               "physics": "/parts/states", "tracker_driver": "/hand/pose", "glove_driver": "/glove/grasp"}


# --- pure helpers (tested in test/bench/test_soak_helpers.py) --------------------------------

def slope_per_min(times_s, values) -> float:
    """Least-squares slope of ``values`` against ``times_s`` [s], per minute; NaN for < 2 points."""
    t = np.asarray(times_s, dtype=float).ravel()
    v = np.asarray(values, dtype=float).ravel()
    if t.size < 2 or np.ptp(t) == 0.0:
        return math.nan
    return float(np.polyfit(t, v, 1)[0] * 60.0)


def rss_summary(times_s, rss_bytes) -> dict[str, float]:
    """Start, end, max RSS [MB] and the slope over the second half of the run [MB/min]."""
    t = np.asarray(times_s, dtype=float).ravel()
    mb = np.asarray(rss_bytes, dtype=float).ravel() / 1e6
    if t.size == 0:
        return {"start_mb": math.nan, "end_mb": math.nan, "max_mb": math.nan, "slope_mb_per_min": math.nan}
    second_half = t >= t[0] + 0.5 * (t[-1] - t[0])
    return {"start_mb": float(mb[0]), "end_mb": float(mb[-1]), "max_mb": float(mb.max()),
            "slope_mb_per_min": slope_per_min(t[second_half], mb[second_half])}


def cpu_summary(cpu_percent) -> dict[str, float]:
    """Mean and p95 of CPU samples [% of one core]; NaN for none."""
    values = np.asarray(cpu_percent, dtype=float).ravel()
    if values.size == 0:
        return {"mean_percent": math.nan, "p95_percent": math.nan, "max_percent": math.nan}
    return {"mean_percent": float(values.mean()), "p95_percent": float(np.percentile(values, 95)),
            "max_percent": float(values.max())}


def node_key(name: str) -> str:
    """A node as messages name it ('/physics', 'physics', the logger 'physics.child') -> 'physics'."""
    return name.strip("/").split(".")[0]


def account(published: int | None, sequences, *, published_when_built: int | None = None,
            subscribed_ns: int | None = None, last_publish_ns: int | None = None) -> dict[str, object]:
    """What became of one publisher's messages, from its publication count and the recorded sequence
    numbers (1, 2, ... in publish order).

    ``before_subscription``: published before its first recorded message (the recorder was not
    subscribed yet). With nothing recorded: all of them if the last publication
    (``last_publish_ns``) came before the recorder subscribed to the topic (``subscribed_ns``),
    else those published while its node was being built (``published_when_built``: no recorder
    can have matched a publisher that new), and the rest are lost.
    ``lost`` = published - before_subscription - recorded; ``gaps``: numbers missing between
    the first and last recorded; ``tail``: published after the last recorded. ``published``
    None (not counted): ``lost`` is the gaps alone. ``beyond_count``: recorded numbers above the
    publication count, which would mean the counter missed publications (must be 0).
    """
    seq = np.unique(np.asarray(sequences, dtype=np.int64).ravel())
    duplicates = int(np.asarray(sequences).size - seq.size)
    recorded = int(seq.size)
    result: dict[str, object] = {"published": published, "recorded": recorded, "duplicates": duplicates}
    if recorded:
        first, last = int(seq[0]), int(seq[-1])
        gaps = (last - first + 1) - recorded
        before = first - 1
        result.update(first_sequence=first, last_sequence=last, gaps=gaps, before_subscription=before)
        if published is None:
            result.update(tail=None, lost=gaps, beyond_count=0)
        else:
            result.update(tail=max(0, published - last), beyond_count=int(np.sum(seq > published)),
                          lost=published - before - recorded)
        return result
    before = min(int(published_when_built or 0), int(published or 0))
    if published and subscribed_ns is not None and last_publish_ns is not None and last_publish_ns < subscribed_ns:
        before = published
    result.update(first_sequence=None, last_sequence=None, gaps=0, before_subscription=before,
                  tail=None if published is None else published - before, beyond_count=0,
                  lost=0 if published is None else published - before)
    return result


_SUBSCRIBED = re.compile(r"\[INFO\] \[(\d+\.\d+)\] \[[^\]]*\]: subscribed to (\S+)")


def subscribed_times_ns(log_text: str) -> dict[str, int]:
    """Topic -> when the recorder subscribed to it [ns, epoch], from its log lines
    ``[INFO] [1765000000.123456789] [session_recorder]: subscribed to /topic [type]``."""
    times: dict[str, int] = {}
    for match in _SUBSCRIBED.finditer(log_text):
        seconds, _, fraction = match.group(1).partition(".")
        times.setdefault(match.group(2), int(seconds) * 1_000_000_000 + int(fraction.ljust(9, "0")[:9]))
    return times


def backlog_max(publish_ns, log_ns) -> int:
    """The most messages of one topic ever published but not yet recorded, seen at each recording
    time (the recorder's queue, at its worst, as far as the recorded messages show it)."""
    published = np.sort(np.asarray(publish_ns, dtype=np.int64).ravel())
    logged = np.sort(np.asarray(log_ns, dtype=np.int64).ravel())
    if logged.size == 0:
        return 0
    waiting = np.searchsorted(published, logged, side="right") - np.arange(1, logged.size + 1)
    return int(max(0, waiting.max()))


def markdown_table(header: list[str], rows: list[list[object]]) -> str:
    """The report's tables: 3 decimals, whole numbers from 1000 up, missing figures as dashes."""
    return tables.markdown_table(header, rows, whole_from=1000.0)


# --- running the graph -------------------------------------------------------------------------

@dataclass
class NodeRun:
    name: str
    process: subprocess.Popen
    log_path: Path
    samples: list[tuple[float, int, float]] = field(default_factory=list)  # (t [s], rss [B], cpu [%])
    ps: object = None
    alive_at_end: bool = False
    exit_code: int | None = None
    killed: bool = False


def _log_text(node: NodeRun) -> str:
    try:
        return node.log_path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


def _wait_for(condition, timeout_s: float, what: str, nodes: list[NodeRun], period_s: float = 0.1) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        for node in nodes:
            if node.process.poll() is not None:
                raise RuntimeError(f"{node.name} exited with {node.process.returncode} while waiting for {what}:\n"
                                   + _log_text(node)[-3000:])
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {what} within {timeout_s:.0f} s")
        time.sleep(period_s)


def _stop(node: NodeRun, timeout_s: float) -> None:
    if node.process.poll() is None:
        node.process.send_signal(signal.SIGINT)
    try:
        node.process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        node.killed = True
        stop_hung(node.process)  # SIGABRT: the log gets where it hung
    node.exit_code = node.process.returncode


def _wait_until_idle(node: NodeRun, timeout_s: float, idle_cpu_fraction: float = 0.1, window_s: float = 1.0) -> float:
    """Poll the process's CPU time until it used less than ``idle_cpu_fraction`` of a core over
    ``window_s`` (it has nothing left to do) or the deadline; returns the time waited [s]."""
    import psutil

    started = time.monotonic()
    try:
        process = psutil.Process(node.process.pid)
        history: list[tuple[float, float]] = []
        while time.monotonic() - started < timeout_s and node.process.poll() is None:
            times = process.cpu_times()
            now = time.monotonic()
            history.append((now, times.user + times.system))
            while len(history) > 1 and now - history[1][0] >= window_s:
                history.pop(0)
            if now - history[0][0] >= window_s and (history[-1][1] - history[0][1]) < idle_cpu_fraction * (now - history[0][0]):
                break
            time.sleep(0.1)
    except psutil.NoSuchProcess:
        pass
    return time.monotonic() - started


def run_soak(duration_s: float, work: Path, *, tracker_rate_hz: float = TRACKER_RATE_HZ, progress: bool = True,
             start_timeout_s: float = 120.0, stop_timeout_s: float = 60.0) -> dict:
    """Run the graph for ``duration_s`` after the recorder has subscribed to every topic, then
    stop it, read the recording back and return every figure (see the module docstring)."""
    import psutil
    from tqdm import tqdm

    from virdas_ros.session.launch import ros_args
    from virdas_ros.ros.dds_profile import use_graph_dds_profile
    from virdas_ros.testing.ros_harness import free_domain_id

    work.mkdir(parents=True, exist_ok=True)
    counts_dir = work / "publication_counts"
    logs = work / "logs"
    logs.mkdir(exist_ok=True)
    nodes: list[NodeRun] = []
    with free_domain_id() as domain_id:
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
               COUNTS_ENV: str(counts_dir), "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1",
               "RCUTILS_CONSOLE_OUTPUT_FORMAT": "[{severity}] [{time}] [{name}]: {message}"}
        use_graph_dds_profile(env)  # one host: the loopback profile, as every node would choose
        table = node_table(work, tracker_rate_hz)
        started_wall = time.time()
        try:
            for name, parameters in table:
                log_path = logs / f"{name}.log"
                with open(log_path, "w", encoding="utf-8") as log:
                    command = [sys.executable, str(COUNTING_RUNNER), "-m", f"virdas_ros.nodes.{name}",
                               *ros_args(parameters)]
                    process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=work)
                node = NodeRun(name, process, log_path)
                nodes.append(node)
                if name == RECORDER:  # the recorder first, up before anything publishes
                    _wait_for(lambda: "recording all topics" in _log_text(node), start_timeout_s,
                              "recorder start", nodes)
                else:
                    _wait_for(lambda: READY_TOPIC[name] in subscribed_times_ns(_log_text(nodes[0])),
                              start_timeout_s, f"the recorder subscribed to {READY_TOPIC[name]} ({name} up)", nodes)
            recorder = nodes[0]
            _wait_for(lambda: set(EXPECTED_TOPICS) <= set(subscribed_times_ns(_log_text(recorder))),
                      start_timeout_s, "recorder subscription to every topic", nodes)
            for node in nodes:
                node.ps = psutil.Process(node.process.pid)
                node.ps.cpu_percent(None)
            psutil.cpu_percent(None)
            machine: list[tuple[float, float, float]] = []  # (t, machine CPU [% of all cores], load average 1 min)
            start = time.monotonic()
            measure_start_wall = time.time()
            bar = tqdm(total=int(round(duration_s)), unit="s", desc="soak", file=sys.stderr, disable=not progress)
            tick = 1
            while True:
                next_s = start + tick * SAMPLE_PERIOD_S
                if next_s > start + duration_s + 1e-9:
                    break
                time.sleep(max(0.0, next_s - time.monotonic()))  # the sampling period, not a synchronisation
                t = time.monotonic() - start
                for node in nodes:
                    if node.process.poll() is not None:
                        continue
                    try:
                        with node.ps.oneshot():
                            node.samples.append((t, node.ps.memory_info().rss, node.ps.cpu_percent(None)))
                    except psutil.NoSuchProcess:
                        pass
                machine.append((t, psutil.cpu_percent(None), os.getloadavg()[0]))
                bar.update(1)
                tick += 1
            bar.close()
            measured_s = time.monotonic() - start
            for node in nodes:
                node.alive_at_end = node.process.poll() is None
            stop_started = time.monotonic()
            for node in reversed(nodes[1:]):  # glove and tracker first, then physics, controller, manager
                _stop(node, stop_timeout_s)
            recorder_drain_s = _wait_until_idle(recorder, stop_timeout_s)
            _stop(recorder, stop_timeout_s)
            stop_s = time.monotonic() - stop_started
        finally:  # after an error or Ctrl-C: stop what is left as politely (SIGINT, the recorder last)
            for node in [*reversed(nodes[1:]), *nodes[:1]]:
                if node.process.poll() is None:
                    _stop(node, 10.0)
    recording = work / "soak.mcap"
    results = {
        "run": {
            "command": " ".join(shlex.quote(a) for a in [Path(sys.executable).name, *sys.argv]),
            "duration_s": float(duration_s), "measured_s": measured_s, "started": time.strftime(
                "%Y-%m-%d %H:%M:%S", time.localtime(started_wall)), "stop_s": stop_s,
            "recorder_drain_s": recorder_drain_s, "tracker_rate_hz": float(tracker_rate_hz),
            "domain_id": domain_id,
            "nodes": {name: parameters for name, parameters in table},
        },
        "machine": machine_info(),
        "machine_load": {"t_s": [m[0] for m in machine], "cpu_percent": [m[1] for m in machine],
                         "loadavg_1min": [m[2] for m in machine]},
        "processes": {
            node.name: {"pid": node.process.pid, "alive_at_end": node.alive_at_end, "exit_code": node.exit_code,
                        "killed": node.killed, "t_s": [s[0] for s in node.samples],
                        "rss_bytes": [s[1] for s in node.samples], "cpu_percent": [s[2] for s in node.samples],
                        "rss": rss_summary([s[0] for s in node.samples], [s[1] for s in node.samples]),
                        "cpu": cpu_summary([s[2] for s in node.samples])}
            for node in nodes},
    }
    subscribed = subscribed_times_ns(_log_text(nodes[0]))
    results.update(analyse(recording, read_counts(counts_dir), subscribed, measure_start_wall))
    return results


def machine_info() -> dict[str, object]:
    import psutil

    info = {"platform": platform.platform(), "python": platform.python_version(), "machine": platform.machine(),
            "logical_cores": os.cpu_count(), "physical_cores": psutil.cpu_count(logical=False),
            "memory_gb": round(psutil.virtual_memory().total / 1e9, 1)}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return info


def read_counts(counts_dir: Path) -> dict[str, dict]:
    """Node -> its publication counts document (bench/publication_counts.py, PublicationCounter.write)."""
    documents = {}
    for path in sorted(Path(counts_dir).glob("*.json")):
        document = json.loads(path.read_text(encoding="utf-8"))
        documents[node_key(document["node"])] = document
    return documents


# --- reading the recording back -----------------------------------------------------------------

def analyse(recording: Path, counts: dict[str, dict], subscribed_ns: dict[str, int], measure_start_wall: float) -> dict:
    """Per topic and publisher: published, before subscription, recorded, lost; the recording's
    size and rate; the recorder's lag; the tracker's rate; the physics' real-time factor."""
    from rclpy.serialization import deserialize_message

    from virdas_ros.bag.reader import BagReader
    from virdas_ros.ros.messages import message_type_from_name

    publishers_of: dict[str, list[str]] = {}
    published: dict[tuple[str, str], dict] = {}
    for process_node, document in counts.items():
        for entry in document.get("publishers", []):
            # The recording names the node of a multi-publisher topic's message (a parameter event's node): a
            # process's second node (a polled subscriber's, say) is matched under its own name.
            node = (node_key(entry["node_name"]) if entry["topic"] in MULTI_PUBLISHER_TOPICS and entry.get("node_name")
                    else process_node)
            key = (entry["topic"], node)
            if key in published:  # two publishers of one topic in one node: summed
                old = published[key]
                published[key] = {
                    "count": old["count"] + entry["count"],
                    "count_when_built": (old.get("count_when_built") or 0) + (entry.get("count_when_built") or 0),
                    "first_ns": min((t for t in (old["first_ns"], entry["first_ns"]) if t is not None), default=None),
                    "last_ns": max((t for t in (old["last_ns"], entry["last_ns"]) if t is not None), default=None)}
            else:
                published[key] = dict(entry)
                publishers_of.setdefault(entry["topic"], []).append(node)

    deserializers = {topic: message_type_from_name(type_name) for topic, (_, type_name) in MULTI_PUBLISHER_TOPICS.items()}
    sequences: dict[tuple[str, str], array] = {}
    publish_times: dict[tuple[str, str], array] = {}
    log_times: dict[tuple[str, str], array] = {}
    states: list[tuple[int, int]] = []  # (/parts/states header stamp [ns], publish time [ns])
    first_log_ns = last_log_ns = None
    total = 0
    event_kinds: dict[str, int] = {}
    reader = BagReader(recording)
    for message in reader.messages():
        total += 1
        first_log_ns = message.log_time_ns if first_log_ns is None else min(first_log_ns, message.log_time_ns)
        last_log_ns = message.log_time_ns if last_log_ns is None else max(last_log_ns, message.log_time_ns)
        topic = message.topic
        if topic in MULTI_PUBLISHER_TOPICS:
            decoded = deserialize_message(message.data, deserializers[topic])
            node = node_key(getattr(decoded, MULTI_PUBLISHER_TOPICS[topic][0]))
            if topic == "/assembly/events":
                kind = EVENT_KIND_NAMES.get(decoded.kind, str(decoded.kind))
                event_kinds[kind] = event_kinds.get(kind, 0) + 1
        else:
            owners = publishers_of.get(topic, [])
            node = owners[0] if len(owners) == 1 else "?"
        key = (topic, node)
        if key not in sequences:
            sequences[key], publish_times[key], log_times[key] = array("q"), array("q"), array("q")
        sequences[key].append(message.sequence)
        publish_times[key].append(message.publish_time_ns)
        log_times[key].append(message.log_time_ns)
        if topic == "/parts/states":
            from virdas_msgs.msg import PartStateArray

            stamp = deserialize_message(message.data, PartStateArray).header.stamp
            states.append((stamp.sec * 1_000_000_000 + stamp.nanosec, message.publish_time_ns))
    problems = list(reader.problems)

    publishers = []
    for key in sorted(set(published) | set(sequences)):
        topic, node = key
        count = published.get(key)
        row = account(None if topic in UNCOUNTED_TOPICS or count is None else count["count"],
                      sequences.get(key, []), subscribed_ns=subscribed_ns.get(topic),
                      published_when_built=None if count is None else count.get("count_when_built"),
                      last_publish_ns=None if count is None else count["last_ns"])
        if count is None and topic not in UNCOUNTED_TOPICS:
            row["note"] = "recorded but no publication count"
        if key in sequences:
            pub = np.frombuffer(publish_times[key], dtype=np.int64)
            log = np.frombuffer(log_times[key], dtype=np.int64)
            lag_ms = (log - pub) * 1e-6
            row.update(lag_p50_ms=float(np.percentile(lag_ms, 50)), lag_p99_ms=float(np.percentile(lag_ms, 99)),
                       lag_max_ms=float(lag_ms.max()), backlog_max=backlog_max(pub, log))
            if topic in subscribed_ns:
                row["first_recorded_after_subscription_ms"] = (int(pub.min()) - subscribed_ns[topic]) * 1e-6
        publishers.append({"topic": topic, "node": node, **row})

    topics = {}
    for row in publishers:
        entry = topics.setdefault(row["topic"], {"publishers": 0, "published": 0, "before_subscription": 0,
                                                 "recorded": 0, "lost": 0, "gaps": 0, "counted": True})
        entry["publishers"] += 1
        if row["published"] is None:
            entry["counted"] = False
        else:
            entry["published"] += row["published"]
        for name in ("before_subscription", "recorded", "lost", "gaps"):
            entry[name] += int(row[name] or 0)
    for entry in topics.values():
        if not entry["counted"]:
            entry["published"] = None

    duration_s = (last_log_ns - first_log_ns) * 1e-9 if total > 1 else math.nan
    size = recording.stat().st_size
    tracker = published.get(("/hand/pose", "tracker_driver"))
    tracker_rate = {}
    if tracker is not None and tracker["count"] > 1:
        tracker_rate["published_rate_hz"] = (tracker["count"] - 1) / ((tracker["last_ns"] - tracker["first_ns"]) * 1e-9)
    poses = publish_times.get(("/hand/pose", "tracker_driver"))
    if poses is not None and len(poses) > 2:
        pub = np.sort(np.frombuffer(poses, dtype=np.int64))
        window = pub[pub >= int(measure_start_wall * 1e9)]
        if window.size > 2:
            intervals_ms = np.diff(window) * 1e-6
            tracker_rate.update(
                measured_rate_hz=(window.size - 1) / ((window[-1] - window[0]) * 1e-9),
                interval_p50_ms=float(np.percentile(intervals_ms, 50)),
                interval_p99_ms=float(np.percentile(intervals_ms, 99)), interval_max_ms=float(intervals_ms.max()))
    physics = {}
    if len(states) > 2:
        rows = np.array(states, dtype=np.int64)
        rows = rows[rows[:, 1] >= int(measure_start_wall * 1e9)]
        if rows.shape[0] > 2:
            sim_s = (rows[:, 0] - rows[0, 0]) * 1e-9
            wall_s = (rows[:, 1] - rows[0, 1]) * 1e-9
            physics["real_time_factor"] = float(sim_s[-1] / wall_s[-1])
            edges = np.arange(0.0, wall_s[-1], 10.0)
            index = np.searchsorted(wall_s, edges)
            windows = [(sim_s[b] - sim_s[a]) / (wall_s[b] - wall_s[a])
                       for a, b in zip(index[:-1], index[1:]) if b > a and wall_s[b] > wall_s[a]]
            if windows:
                physics.update(rtf_10s_min=float(min(windows)), rtf_10s_max=float(max(windows)))
            physics["rtf_10s"] = [float(w) for w in windows]
            physics["states_rate_hz"] = float((rows.shape[0] - 1) / wall_s[-1])
    poses_published = published.get(("/hand/pose", "tracker_driver"), {}).get("count")
    wrenches_published = published.get(("/hand/wrench", "stiffness_controller"), {}).get("count")
    graph = {"events_by_kind": dict(sorted(event_kinds.items())),
             "wrenches_per_pose": wrenches_published / poses_published if poses_published else math.nan}
    return {
        "graph": graph,
        "recording": {"path": str(recording), "bytes": size, "messages": total, "duration_s": duration_s,
                      "bytes_per_s": size / duration_s if duration_s > 0 else math.nan,
                      "messages_per_s": total / duration_s if duration_s > 0 else math.nan,
                      "complete": reader.complete, "problems": problems},
        "topics": dict(sorted(topics.items())),
        "publishers": publishers,
        "tracker": tracker_rate,
        "physics": physics,
        "subscribed_ns": subscribed_ns,
    }


# --- the report ---------------------------------------------------------------------------------

def total_lost(results: dict) -> int:
    return sum(int(row["lost"] or 0) for row in results["publishers"])


def write_report(results: dict, out_dir: Path, label: str = "") -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    plot(results, out_dir)
    run, machine = results["run"], results["machine"]
    minutes = run["measured_s"] / 60.0
    load = results["machine_load"]
    nodes_cpu = sum(p["cpu"]["mean_percent"] for p in results["processes"].values() if p["cpu_percent"])
    lines = [
        "# Soak: the graph one process per node, tracker at 1 kHz, every topic recorded",
        "",
        f"Generated by `bench/soak.py` (`{run['command']}`), started {run['started']}. "
        f"Measured for **{run['measured_s']:.0f} s ({minutes:.1f} min)**.",
    ]
    if label:
        lines += ["", f"**{label}**"]
    lines += [
        "",
        f"Machine: {machine.get('cpu', machine['machine'])}, {machine['logical_cores']} logical cores "
        f"({machine['physical_cores']} physical), {machine['memory_gb']} GB; {machine['platform']}; "
        f"Python {machine['python']}. Whole-machine CPU during the run: mean "
        f"{np.mean(load['cpu_percent']) if load['cpu_percent'] else math.nan:.0f} % of all cores "
        f"(the graph's nodes together: {nodes_cpu:.0f} % of one core on average; the rest is other processes), "
        f"load average (1 min) {min(load['loadavg_1min'], default=math.nan):.2f} to "
        f"{max(load['loadavg_1min'], default=math.nan):.2f}.",
        "",
        "The graph: " + ", ".join(f"`{name}`" for name in run["nodes"]) + " (each its own process, started in this "
        "order on a private domain with LOCALHOST discovery); tracker `source:=synthetic rate_hz:=1000`, "
        "from the peg's centre of mass a 20 mm lift over 3 s, a hold, again every 6 s (looped); the synthetic "
        "glove closed from 1 s on, so the hand holds the peg and lifts it again and again; recorder `all:=true`. "
        "The measurement starts once the recorder "
        "has subscribed to every topic and the tracker publishes. Stop: SIGINT to each node, the recorder last "
        f"once idle (it drained for {run['recorder_drain_s']:.1f} s; the whole stop took {run['stop_s']:.1f} s).",
        "",
        "## Messages",
        "",
        f"**Lost in all: {total_lost(results)}** (published - before subscription - recorded, summed over every "
        "counted publisher).",
        "",
        "Published: each node's own count of successful `publish` calls (`bench/publication_counts.py`, "
        "into `VIRDAS_PUBLICATION_COUNTS_DIR`). Recorded: distinct DDS publication sequence numbers per publisher in the "
        "MCAP. Before subscription: the messages a publisher sent before its first recorded one (the first recorded "
        "sequence number - 1): the recorder subscribes to a topic only once it has discovered a publisher, so the "
        "first messages of each publisher precede the subscription; these are not counted as lost. "
        "`/rosout` is published by rcl, not counted: only gaps in its sequence numbers can show a loss.",
        "",
    ]
    rows = []
    for topic, entry in results["topics"].items():
        rows.append([f"`{topic}`", entry["publishers"], entry["published"], entry["before_subscription"],
                     entry["recorded"], entry["gaps"], entry["lost"]])
    lines += [markdown_table(["topic", "publishers", "published", "before subscription", "recorded", "gaps",
                              "lost"], rows), "", "Per publisher, with the recorder's lag (receive - publish time) "
              f"and its worst backlog (published, not yet received; its history holds {READER_DEPTH} per topic, "
              f"the streams' publishers {WRITER_DEPTH}):", ""]
    rows = []
    for row in results["publishers"]:
        rows.append([f"`{row['topic']}`", row["node"], row["published"], row["before_subscription"], row["recorded"],
                     row.get("first_recorded_after_subscription_ms"), row["gaps"], row["tail"], row["lost"],
                     row.get("lag_p50_ms"), row.get("lag_p99_ms"), row.get("lag_max_ms"), row.get("backlog_max")])
    lines += [markdown_table(["topic", "node", "published", "before subscription", "recorded",
                              "first recorded, after subscribing [ms]", "gaps", "tail", "lost", "lag p50 [ms]",
                              "lag p99 [ms]", "lag max [ms]", "backlog max"], rows), ""]
    rec = results["recording"]
    lines += [
        "## Recording",
        "",
        markdown_table(["size [MB]", "messages", "span [s]", "rate [MB/s]", "rate [msg/s]", "complete", "problems"],
                       [[rec["bytes"] / 1e6, rec["messages"], rec["duration_s"], rec["bytes_per_s"] / 1e6,
                         rec["messages_per_s"], rec["complete"], len(rec["problems"])]]),
        "",
    ]
    tracker, physics = results["tracker"], results["physics"]
    lines += [
        "## Tracker and physics",
        "",
        markdown_table(["tracker rate, published [Hz]", "tracker rate, in the window [Hz]", "pose interval p50 [ms]",
                        "p99 [ms]", "max [ms]", "physics real-time factor", "over 10 s: min", "max",
                        "part states [Hz]"],
                       [[tracker.get("published_rate_hz"), tracker.get("measured_rate_hz"),
                         tracker.get("interval_p50_ms"), tracker.get("interval_p99_ms"), tracker.get("interval_max_ms"),
                         physics.get("real_time_factor"), physics.get("rtf_10s_min"), physics.get("rtf_10s_max"),
                         physics.get("states_rate_hz")]]),
        "",
        f"The tracker reached {100.0 * (tracker.get('measured_rate_hz') or math.nan) / run['tracker_rate_hz']:.0f} % "
        f"of its {run['tracker_rate_hz']:g} Hz in the window (its samples lie on a grid, and a late timer tick "
        "publishes the ones it missed, in a burst: hence the short intervals). "
        "Tracker rate: from its first to its last publication (published) and from the recorded publish times "
        "within the measurement window; the interval is between consecutive recorded poses' publish times. "
        "Real-time factor: simulated time (the part states' stamps) over wall time (their publish times).",
        "",
        f"The stiffness controller published {results['graph']['wrenches_per_pose']:.3f} wrenches per hand pose "
        "published: it takes every pose waiting and acts on the newest (`newest_pose_only`), so fewer wrenches "
        "than poses means poses that had a newer one behind them, not a loss. Events recorded, by kind: "
        + (", ".join(f"{kind} {count}" for kind, count in results["graph"]["events_by_kind"].items()) or "none") + ".",
        "",
        "## Memory and CPU per node",
        "",
    ]
    rows = []
    for name, process in results["processes"].items():
        rows.append([name, process["alive_at_end"], process["exit_code"], process["rss"]["start_mb"],
                     process["rss"]["end_mb"], process["rss"]["max_mb"], process["rss"]["slope_mb_per_min"],
                     process["cpu"]["mean_percent"], process["cpu"]["p95_percent"]])
    lines += [
        markdown_table(["node", "alive at end", "exit code", "RSS start [MB]", "RSS end [MB]", "RSS max [MB]",
                        "RSS slope, 2nd half [MB/min]", "CPU mean [%]", "CPU p95 [%]"], rows),
        "",
        "RSS and CPU sampled every second (psutil); CPU in percent of one core. The slope is a least-squares line "
        "over the second half of the run. Plots: `soak_rss.png`, `soak_cpu.png`; every sample in "
        "`soak_results.json`.",
        "",
        "![RSS per node](soak_rss.png)",
        "",
        "![CPU per node](soak_cpu.png)",
        "",
    ]
    path = out_dir / "soak_report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def plot(results: dict, out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for what, key, scale, unit in (("rss", "rss_bytes", 1e-6, "RSS [MB]"), ("cpu", "cpu_percent", 1.0, "CPU [% of one core]")):
        figure, axes = plt.subplots(figsize=(9, 5))
        for name, process in results["processes"].items():
            axes.plot(np.asarray(process["t_s"]) / 60.0, np.asarray(process[key], dtype=float) * scale, label=name,
                      linewidth=1.0)
        if what == "cpu" and results["machine_load"]["t_s"]:
            cores = results["machine"]["logical_cores"] or 1
            axes.plot(np.asarray(results["machine_load"]["t_s"]) / 60.0,
                      np.asarray(results["machine_load"]["cpu_percent"]) * cores, "k:", linewidth=1.0,
                      label=f"whole machine ({cores} cores)")
        axes.set_xlabel("time [min]")
        axes.set_ylabel(unit)
        axes.set_title(f"Soak, {results['run']['measured_s'] / 60.0:.1f} min: {unit.split(' [')[0]} per node")
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize=8)
        figure.tight_layout()
        figure.savefig(out_dir / f"soak_{what}.png", dpi=110)
        plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="how long to measure (default 10)")
    parser.add_argument("--rate", type=float, default=TRACKER_RATE_HZ, help="tracker rate [Hz] (default 1000)")
    parser.add_argument("--out-dir", type=Path, default=OUT_DIR, help="where the report goes (default bench/)")
    parser.add_argument("--work", type=Path, help="keep the recording and logs here (default: a temporary directory)")
    parser.add_argument("--label", default="", help="a line printed at the top of the report")
    parser.add_argument("--report-only", action="store_true", help="rewrite the report from soak_results.json")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    json_path = args.out_dir / "soak_results.json"
    if args.report_only:
        results = json.loads(json_path.read_text(encoding="utf-8"))
        print(write_report(results, args.out_dir, args.label or results.get("label", "")))
        return 0
    if args.work is not None:
        results = run_soak(args.minutes * 60.0, args.work, tracker_rate_hz=args.rate, progress=not args.quiet)
    else:
        with tempfile.TemporaryDirectory(prefix="virdas_soak_") as work:
            results = run_soak(args.minutes * 60.0, Path(work), tracker_rate_hz=args.rate, progress=not args.quiet)
    results["label"] = args.label
    args.out_dir.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(results, indent=1), encoding="utf-8")
    report = write_report(results, args.out_dir, args.label)
    print(f"lost: {total_lost(results)}; report: {report}")
    for name, process in results["processes"].items():
        print(f"{name}: alive at end {process['alive_at_end']}, exit {process['exit_code']}, "
              f"RSS {process['rss']['start_mb']:.0f} -> {process['rss']['end_mb']:.0f} MB, "
              f"CPU mean {process['cpu']['mean_percent']:.0f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
