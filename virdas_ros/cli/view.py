"""Watch (and drive) a running session in the browser.

The web view node on its own, with a virtual hand or a Foxglove live server on request.
"""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path


def add_view_arguments(parser: argparse.ArgumentParser, with_view_flag: bool = False) -> None:
    """The view's options, shared by ``virdas view`` and ``virdas run --view``."""
    group = parser.add_argument_group("live view (docs/web-view.md)")
    if with_view_flag:
        group.add_argument("--view", action="store_true",
                           help="serve the session in a browser (viser) while it runs, from a process of its own; "
                           "prints the URL")
    group.add_argument("--host", default="127.0.0.1",
                       help="address the view listens on (default 127.0.0.1: this machine only; 0.0.0.0 for every interface)")
    group.add_argument("--port", type=int, default=8080, help="HTTP and websocket port of the page (default 8080)")
    group.add_argument("--max-rate", type=float, default=30.0, metavar="HZ",
                       help="most view updates per second sent to the browser (default 30; the newest state only)")
    group.add_argument("--virtual-hand", action="store_true",
                       help="drive the hand from the page: a gizmo to drag (the hand pose) and a grasp button and "
                       "G key (the glove); publishes /hand/pose, /glove/grasp and /glove/joint_states")
    group.add_argument("--foxglove", action="store_true",
                       help="also serve the topics to the Foxglove app (foxglove-sdk websocket server)")
    group.add_argument("--foxglove-port", type=int, default=8765, help="port of the Foxglove server (default 8765)")


def view_parameters(args: argparse.Namespace) -> dict[str, object] | None:
    """The web view node's parameters from the options; None when no view was asked for."""
    wanted = getattr(args, "view", True) or args.virtual_hand or args.foxglove
    if not wanted:
        return None
    return view_options(args)


def view_options(args: argparse.Namespace) -> dict[str, object]:
    """The web view node's parameters from the options."""
    return {"host": args.host, "port": int(args.port), "max_rate_hz": float(args.max_rate),
            "virtual_hand": bool(args.virtual_hand), "foxglove": bool(args.foxglove),
            "foxglove_port": int(args.foxglove_port)}


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "view", help="watch a running session in the browser (and drive it with a virtual hand)",
        description="Start the web view node on a scene: it shows the parts, joints, contacts, the hand and its "
        "spring, the stiffness and the events of a graph running on this ROS domain (virdas run, or the nodes "
        "one per process), at http://HOST:PORT/. Ctrl-C stops it. To run a session with its view: "
        "virdas run SCENE --view.")
    parser.add_argument("scene", type=Path, help="scene YAML file of the session (docs/scene-format.md)")
    add_view_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from virdas_ros.nodes.web_view import WebViewNode
    from virdas_ros.ros.dds_profile import use_graph_dds_profile

    parameters = {"scene": str(args.scene), **view_options(args)}
    context = Context()
    use_graph_dds_profile()
    rclpy.init(context=context)
    node = None
    try:
        node = WebViewNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
        print(f"virdas view: open {node.view.url} in a browser (Ctrl-C stops)", flush=True)
        if node.foxglove is not None:
            print(f"virdas view: Foxglove live at ws://{args.host}:{node.foxglove.port}", flush=True)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        stop = threading.Event()
        # Ctrl-C and SIGTERM end the spin here: rclpy's own handler did not stop this
        # process's context (it spun on after SIGINT), and viser's threads keep it alive.
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda *_: stop.set())
        try:
            while context.ok() and not stop.is_set():
                executor.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        print("virdas view: stopped", flush=True)
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


