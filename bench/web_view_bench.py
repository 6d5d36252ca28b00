"""What the live view costs the graph: the physics' real-time factor and compute per simulated second, with no
view, with the view serving and with a headless browser connected, interleaved in one run (the peg recording).

Run:  .venv/bin/python bench/web_view_bench.py [--rounds N]   (also a case of `make bench`: bench/run_all.py)
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

SCENE = REPO / "scenes" / "peg_in_hole.yaml"
BAG = REPO / "bags" / "peg_in_hole.mcap"
NOTE = ("Real-time factor: simulated seconds over wall seconds of the session; the replay runs on simulated time, "
        "as fast as the graph keeps up (docs/simulated-time.md), so it is the graph's throughput, not capped at 1. "
        "Physics CPU: the wall time inside the physics' steps and publications per simulated second (it includes "
        "time the physics thread was preempted by other processes). The browser is headless Chromium drawing WebGL "
        "in software on the same 2 CPUs as the graph.")
CONDITIONS = ("no view", "view, no browser", "view, browser connected")


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _timed(function, totals: list[float]):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[0] += time.perf_counter() - start
    return wrapper


def one_session(context, condition: str, folder: Path, browser=None) -> dict:
    """One replay of the peg recording under ``condition``; the physics' figures over the session."""
    from virdas_ros.graph import ComposedGraph, GraphOptions

    view = None if condition == "no view" else {"port": _free_port()}
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, experience_table=folder / f"experience-{time.time_ns()}.json",
                                       view=view), context)
    try:
        physics = graph.nodes["physics"]
        busy = [0.0]
        # The physics' own work: its steps and its publications (the view adds a subscriber to the latter).
        physics.engine.step = _timed(physics.engine.step, busy)
        physics.publish_outputs = _timed(physics.publish_outputs, busy)
        clients = 0
        if browser is not None:
            web_view = graph.nodes["web_view"]
            browser.call("Page.navigate", url=web_view.view.url)
            player = graph.nodes["bag_player"]
            player.playback_clock.pause()  # the page loads before the session starts, as a user would have it open
            graph.spin_until(lambda: web_view.view.client_count > 0, timeout_s=120)
            player.playback_clock.resume()
        steps_before, started = physics.steps_done, time.monotonic()
        wall_s = graph.run()
        wall_s = time.monotonic() - started
        simulated_s = (physics.steps_done - steps_before) * physics.engine.timestep
        if browser is not None:
            clients = graph.nodes["web_view"].view.client_count
            browser.call("Page.navigate", url="about:blank")
        frames = graph.nodes["web_view"].frames_pushed if view is not None else 0
        joints = sorted(f"{name} ({joint.type})" for name, joint in physics.engine.joints.items())
    finally:
        graph.close()
    return {"condition": condition, "real_time_factor": simulated_s / wall_s,
            "physics_cpu_s_per_sim_s": busy[0] / simulated_s, "view_frames": frames,
            "view_frames_per_s": frames / wall_s, "browser_clients": clients, "joints": ", ".join(joints) or "none"}


def measure(rounds: int = 2, folder: Path | None = None) -> dict:
    """Every condition once per round, in turn (a drifting machine load falls on all of them alike)."""
    from virdas_ros.testing.browser import HeadlessChromium, find_chromium
    from virdas_ros.testing.ros_harness import ros_graph

    folder = Path(folder or tempfile.mkdtemp(prefix="virdas-view-bench-"))
    chromium = find_chromium()
    conditions = CONDITIONS if chromium else CONDITIONS[:2]
    sessions = []
    load_start = os.getloadavg()[0]
    with ros_graph() as graph:
        browser = HeadlessChromium("about:blank", executable=chromium).__enter__() if chromium else None
        try:
            for round_index in range(rounds):
                for condition in conditions:
                    session = one_session(graph.context, condition, folder,
                                          browser if condition == "view, browser connected" else None)
                    session["round"] = round_index + 1
                    sessions.append(session)
        finally:
            if browser is not None:
                browser.__exit__(None, None, None)
    rows = []
    for condition in conditions:
        runs = [s for s in sessions if s["condition"] == condition]
        rows.append({
            "variant": condition,
            "real_time_factor": statistics.median(s["real_time_factor"] for s in runs),
            "physics_cpu_s_per_sim_s": statistics.median(s["physics_cpu_s_per_sim_s"] for s in runs),
            "view_frames_per_s": statistics.median(s["view_frames_per_s"] for s in runs),
            "runs": len(runs),
            "joints_at_end": "; ".join(sorted({s["joints"] for s in runs})),
        })
    note = ("" if chromium else " No Chromium on this machine: the browser condition was not run.")
    return {"title": "Live view: the physics with and without the view and a connected browser (peg recording, composed graph)",
            "rows": rows, "sessions": sessions, "load_average_1min": {"start": load_start, "end": os.getloadavg()[0]},
            "note": ("Medians over the rounds, conditions interleaved in one run. " + NOTE + note)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args(argv)
    result = measure(args.rounds)
    for session in result["sessions"]:
        print(session)
    for row in result["rows"]:
        print(row)
    print(result["load_average_1min"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
