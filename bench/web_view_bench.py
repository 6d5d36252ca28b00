"""What the live view costs the graph: the physics' real-time factor and compute per simulated second, with no
view, with the view serving and with a headless browser connected, interleaved in one run (the peg recording);
the view as `virdas run --view` runs it (a process of its own) and on the graph's executor in its process
(``GraphOptions.view_in_process``, the layout before).

Run:  .venv/bin/python bench/web_view_bench.py [--rounds N]   (also a case of `make bench`: bench/run_all.py)
"""

from __future__ import annotations

import argparse
import math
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
NOTE = ("Real-time factor: simulated seconds over wall seconds of the session. On simulated time the replay runs "
        "as fast as the graph keeps up (docs/simulated-time.md), so it is the graph's throughput, not capped at 1; "
        "on the wall clock (`--real-time`, as a live session) it says whether the physics keeps real time: there it "
        "is the simulated over the wall time of the part states the physics published, from 0.5 s into the session "
        "(its first ticks catch up the wait of setting the page up) to its end. "
        "Physics CPU: the CPU time of the physics' steps and publications per simulated second (its thread's own "
        "time: preemption by other processes does not count). The browser is headless Chromium drawing WebGL "
        "in software on the same 2 CPUs as the graph. 'view process': the view as `virdas run --view` starts it, "
        "a process of its own; 'view in process': the view node on the graph's executor in the graph's process. "
        "View frames per second: over the view's life (its start-up included); view CPU: the view process's CPU "
        "time over the session's wall time, on the other core when there is one free.")
CONDITIONS = ("no view", "view in process, no browser", "view in process, browser connected",
              "view process, no browser", "view process, browser connected")
PAGE_TEXT = "document.body ? document.body.innerText : ''"
WARM_UP_S = 0.5  # the start of a wall-clock session left out of its real-time factor


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _timed(function, totals: list[float]):
    """``function`` adding the CPU time its thread spends in it to ``totals[0]`` (time preempted by other
    processes, such as the browser, does not count)."""
    def wrapper(*args, **kwargs):
        start = time.thread_time()
        try:
            return function(*args, **kwargs)
        finally:
            totals[0] += time.thread_time() - start
    return wrapper


def one_session(context, condition: str, folder: Path, browser=None, real_time: bool = False) -> dict:
    """One replay of the peg recording under ``condition`` (on simulated time, or on the wall clock as a
    live session with ``real_time``); the physics' figures over the session."""
    from virdas_ros.session.graph import ComposedGraph, GraphOptions

    import psutil

    view = None if condition == "no view" else {"port": _free_port()}
    in_process = condition.startswith("view in process")
    load = os.getloadavg()[0]
    view_started = time.monotonic()
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, experience_table=folder / f"experience-{time.time_ns()}.json",
                                       view=view, view_in_process=in_process, real_time=real_time), context)
    view_process = graph.view_process
    page_connected = None
    try:
        physics = graph.nodes["physics"]
        busy = [0.0]
        # The physics' own work: its steps and its publications (the view adds a subscriber to the latter).
        physics.engine.step = _timed(physics.engine.step, busy)
        published: list[tuple[float, float]] = []  # (wall time, simulated time) of each part-state publication
        timed_publish = _timed(physics.publish_outputs, busy)

        def publish_outputs(*args, **kwargs):
            published.append((time.monotonic(), physics.engine.time))
            return timed_publish(*args, **kwargs)

        physics.publish_outputs = publish_outputs
        if browser is not None:
            url = graph.nodes["web_view"].view.url if in_process else view_process.url
            browser.call("Page.navigate", url=url)
            player = graph.nodes["bag_player"]
            player.playback_clock.pause()  # the page loads before the session starts, as a user would have it open
            # The panels come over the page's websocket: drawn, the page is connected to the view.
            graph.spin_until(lambda: "Stiffness" in (browser.evaluate(PAGE_TEXT) or ""), timeout_s=120)
            player.playback_clock.resume()
        view_cpu = psutil.Process(view_process.process.pid) if view_process is not None else None
        view_cpu_before = sum(view_cpu.cpu_times()[:2]) if view_cpu is not None else 0.0
        steps_before, started = physics.steps_done, time.monotonic()
        graph.run()
        wall_s = time.monotonic() - started
        simulated_s = (physics.steps_done - steps_before) * physics.engine.timestep
        # On the wall clock: simulated over wall time of the part states published during the session, from
        # WARM_UP_S on (the first ticks catch up what the setup above kept waiting) to the last.
        session = [(wall, sim) for wall, sim in published if wall >= started + WARM_UP_S]
        real_time_factor = ((session[-1][1] - session[0][1]) / (session[-1][0] - session[0][0]) if len(session) > 1
                            else math.nan)
        view_cpu_s = sum(view_cpu.cpu_times()[:2]) - view_cpu_before if view_cpu is not None else 0.0
        if browser is not None:
            page_connected = "Stiffness" in (browser.evaluate(PAGE_TEXT) or "")
            browser.call("Page.navigate", url="about:blank")
        frames = graph.nodes["web_view"].frames_pushed if in_process else 0
        view_life_s = time.monotonic() - view_started
        joints = sorted(f"{name} ({joint.type})" for name, joint in physics.engine.joints.items())
    finally:
        graph.close()
    if view_process is not None:  # its stop line, once it has stopped
        frames = (view_process.frames_pushed or (0, 0))[0]
        view_life_s = time.monotonic() - view_started
    return {"condition": condition, "clock": "wall (--real-time)" if real_time else "simulated",
            "real_time_factor": real_time_factor if real_time else simulated_s / wall_s,
            "physics_cpu_s_per_sim_s": busy[0] / simulated_s, "view_frames": frames,
            "view_frames_per_s": frames / view_life_s if view is not None else 0.0,
            "view_process_cpu_s_per_s": view_cpu_s / wall_s, "page_connected": page_connected,
            "load_average_1min": load, "joints": ", ".join(joints) or "none"}


def measure(rounds: int = 2, folder: Path | None = None, clocks: tuple[bool, ...] = (False, True)) -> dict:
    """Every condition once per round and clock (simulated, wall), in turn (a drifting machine load falls
    on all of them alike)."""
    from virdas_ros.testing.browser import HeadlessChromium, find_chromium
    from virdas_ros.testing.ros_harness import ros_graph

    folder = Path(folder or tempfile.mkdtemp(prefix="virdas-view-bench-"))
    chromium = find_chromium()
    conditions = CONDITIONS if chromium else tuple(c for c in CONDITIONS if "browser" not in c)
    sessions = []
    load_start = os.getloadavg()[0]
    with ros_graph() as graph:
        browser = HeadlessChromium("about:blank", executable=chromium).__enter__() if chromium else None
        try:
            for round_index in range(rounds):
                for real_time in clocks:
                    for condition in conditions:
                        session = one_session(graph.context, condition, folder,
                                              browser if "browser connected" in condition else None, real_time)
                        session["round"] = round_index + 1
                        sessions.append(session)
        finally:
            if browser is not None:
                browser.__exit__(None, None, None)
    rows = []
    clocks_run = list(dict.fromkeys(s["clock"] for s in sessions))
    for clock in clocks_run:
        for condition in conditions:
            runs = [s for s in sessions if s["condition"] == condition and s["clock"] == clock]
            rows.append({
                "variant": condition,
                "clock": clock,
                "real_time_factor": statistics.median(s["real_time_factor"] for s in runs),
                "physics_cpu_s_per_sim_s": statistics.median(s["physics_cpu_s_per_sim_s"] for s in runs),
                "view_frames_per_s": statistics.median(s["view_frames_per_s"] for s in runs),
                "view_process_cpu_s_per_s": statistics.median(s["view_process_cpu_s_per_s"] for s in runs),
                "runs": len(runs),
                "joints_at_end": "; ".join(sorted({s["joints"] for s in runs})),
            })
    note = ("" if chromium else " No Chromium on this machine: the browser conditions were not run.")
    return {"title": "Live view: the physics with and without the view and a connected browser (peg recording, composed graph)",
            "rows": rows, "sessions": sessions,
            "columns": ["variant", "clock", "real_time_factor", "physics_cpu_s_per_sim_s", "view_frames_per_s",
                        "view_process_cpu_s_per_s", "runs", "joints_at_end"],
            "load_average_1min": {"start": load_start, "end": os.getloadavg()[0]},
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
