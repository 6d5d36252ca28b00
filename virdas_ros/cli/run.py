"""Run the whole graph composed in one process: a scene, a recording (or synthetic input), MCAP."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from virdas_ros.ros.dds_profile import use_graph_dds_profile

VIRTUAL_HAND_DURATION_S = 600.0


def add_mode_argument(parser: argparse.ArgumentParser) -> None:
    """``--mode``, one of the simulation modes (physics.interface.MODES): ``virdas run`` and ``virdas replay``."""
    from virdas_ros.physics.interface import MODES  # numpy: loaded only when this command's parser is built

    parser.add_argument("--mode", choices=MODES, default="physical",
                        help="physical: forces, joints, contacts, dynamics; geometric: parts follow the hand "
                        "within their joints' free motion (default physical)")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="run the graph composed in one process on a scene",
        description="Start every node of the graph in one process: the bag player (or synthetic tracker "
        "and glove drivers), the constraint manager, the stiffness controller, the physics and, with "
        "--record, the session recorder; with --view the web view runs beside it as a process of its own, on the "
        "same ROS domain, and stops with the session. Honours ROS_DOMAIN_ID.")
    parser.add_argument("scene", type=Path, help="scene YAML file (docs/scene-format.md)")
    parser.add_argument("--bag", type=Path, help="hand pose and glove recording to replay (default: synthetic input)")
    add_mode_argument(parser)
    parser.add_argument("--record", type=Path, help="record every topic of the session to this MCAP file")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds of session time (default: the bag's length plus 1 s, or 8 s)")
    parser.add_argument("--real-time", action="store_true",
                        help="play --bag on the wall clock, as live input would come (default: on simulated time, "
                        "in lockstep with the graph, as fast as the machine allows; docs/simulated-time.md)")
    parser.add_argument("--rate", type=float, default=1.0, help="playback rate of --bag with --real-time (default 1)")
    parser.add_argument("--physics-rate", type=float, metavar="HZ", help="physics step rate (default: the node's)")
    parser.add_argument("--experience-table", type=Path, help="stiffness experience table (JSON)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    from virdas_ros.cli.view import add_view_arguments

    add_view_arguments(parser, with_view_flag=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from virdas_ros.cli.view import view_parameters

    view = view_parameters(args)
    duration_s = args.duration
    if duration_s is None and view is not None and view.get("virtual_hand"):
        duration_s = VIRTUAL_HAND_DURATION_S  # a person at the mouse: no recording sets the length
    summary = run_session(args.scene, bag=args.bag, mode=args.mode, record=args.record, duration_s=duration_s,
                          rate=args.rate, real_time=args.real_time, physics_rate_hz=args.physics_rate,
                          experience_table=args.experience_table, progress=not args.quiet, view=view)
    for key, value in summary.items():
        print(f"{key}: {value}")
    return 0


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def _interrupt_sets(interrupted: threading.Event, received: list[str]) -> Iterator[None]:
    """While inside, SIGINT (Ctrl-C) and SIGTERM set ``interrupted`` (and name themselves in ``received``)
    instead of raising KeyboardInterrupt or ending the process."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signals reach the main thread only
        return

    def stop(signum: int, frame: object) -> None:
        received.append("Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name)
        interrupted.set()
    previous = {signum: signal.signal(signum, stop) for signum in STOP_SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _run(graph, progress: bool) -> tuple[float, bool]:
    """Run the session with a progress bar; its wall seconds, and whether it ran to its planned end."""
    from tqdm import tqdm

    bar = tqdm(total=round(graph.planned_duration_s(), 1), unit="s", desc="session", disable=not progress,
               file=sys.stderr, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s")

    def show(elapsed_s: float, total_s: float) -> None:
        bar.n = round(elapsed_s, 1)
        bar.refresh()

    wall_s = graph.run(show)
    complete = not graph.interrupted.is_set()
    if complete:
        bar.n = bar.total
    bar.close()
    return wall_s, complete


def run_session(scene: Path, *, bag: Path | None = None, mode: str = "physical", record: Path | None = None,
                duration_s: float | None = None, rate: float = 1.0, real_time: bool = False,
                physics_rate_hz: float | None = None,
                experience_table: Path | None = None, progress: bool = True,
                extra_parameters: dict | None = None, view: dict | None = None) -> dict[str, str]:
    """Run one composed session and return a summary: final joints and part positions."""
    import rclpy
    from rclpy.context import Context
    from virdas_ros.session.graph import ComposedGraph, GraphOptions
    from virdas_ros.nodes.physics import PhysicsNode

    options = GraphOptions(scene=Path(scene), bag=bag, mode=mode, record=record, duration_s=duration_s, rate=rate,
                           real_time=real_time, physics_rate_hz=physics_rate_hz, experience_table=experience_table,
                           extra_parameters=extra_parameters or {}, view=view)
    context = Context()
    use_graph_dds_profile()
    # Ctrl-C (or SIGTERM) ends the session as its planned end does (nodes stopped, the recording closed,
    # the summary printed): the handler only sets a flag that run() checks between callbacks. rclpy's own
    # handlers would shut the context down under the running callbacks, and Python's would raise
    # KeyboardInterrupt inside one of them.
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    graph = None
    interrupted = threading.Event()  # a signal while the graph is built too: the session then ends at once
    received: list[str] = []
    try:
        with _interrupt_sets(interrupted, received):
            graph = ComposedGraph(options, context)
            graph.interrupted = interrupted
            physics = graph.node("physics", PhysicsNode)
            # Over the wall time spun: on the wall clock the physics ticks while the graph is built too.
            engine_start_s = physics.engine.time
            wall_s, complete = _run(graph, progress)
        simulated_s = physics.engine.time - engine_start_s
        summary = {} if complete else {"stopped": f"{received[0]} after {wall_s:.1f} s"}
        summary |= {
            "clock": "simulated (lockstep)" if options.lockstep else "wall (real time)",
            "real-time factor": f"{simulated_s / wall_s:.2f} ({simulated_s:.2f} s simulated in {wall_s:.2f} s)",
            "joints": ", ".join(f"{name} ({joint.type})" for name, joint in sorted(physics.engine.joints.items())) or "none",
        }
        for name in physics.engine.part_names:
            position_m = physics.engine.part2world(name)[:3, 3]
            summary[f"{name} position [m]"] = "[" + ", ".join(f"{v:.5f}" for v in position_m) + "]"
        if record is not None:
            summary["recording"] = str(record)
        return summary
    finally:
        if graph is not None:
            graph.close()
        rclpy.try_shutdown(context=context)
