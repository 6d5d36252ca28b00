"""Re-simulate a recorded session: the physics in lockstep with its clock, fed its recorded inputs."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from virdas_ros.cli.run import add_mode_argument
from virdas_ros.ros.dds_profile import use_graph_dds_profile


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "replay", help="re-simulate a recorded session's physics in lockstep and compare",
        description="Plays a session recording's clock into the physics node in lockstep (simulated time, as fast "
        "as the physics steps); the physics "
        "takes the recorded hand wrenches and joint specs at their recorded times (not live ones), so every "
        "re-simulation steps through the same inputs. Records the re-simulated part states and compares "
        "them with the recording's.")
    parser.add_argument("session", type=Path, help="a session recording (virdas run --record, virdas demo)")
    parser.add_argument("--scene", type=Path, required=True, help="the session's scene")
    parser.add_argument("-o", "--output", type=Path, required=True, help="MCAP file for the re-simulated states")
    add_mode_argument(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    resimulate(args.session, args.scene, args.output, mode=args.mode)
    difference = compare_part_states(args.session, args.output)
    print(f"re-simulated part states: {args.output}")
    print(f"largest difference from the recorded states at common stamps: {difference['max_m']:.3g} m "
          f"over {difference['stamps']} stamps")
    return 0


def resimulate(session: Path, scene: Path, output: Path, *, mode: str = "physical", context=None,
               settle_s: float = 0.5, wall_timeout_s: float = 600.0) -> None:
    """Run player (the clock, in lockstep with the physics), physics (recorded inputs) and a recorder of /parts/states."""
    import rclpy
    from rclpy.context import Context
    from virdas_ros.ros.executors import COMPOSED_EXECUTOR, make_executor
    from rclpy.parameter import Parameter

    from virdas_ros.session.graph import RecorderThread, serve_queued_events

    from virdas_ros.nodes.bag_player import BagPlayer
    from virdas_ros.nodes.physics import PhysicsNode
    from virdas_ros.nodes.session_recorder import SessionRecorder

    own_context = context is None
    if own_context:
        context = Context()
        use_graph_dds_profile()
        rclpy.init(context=context)
    executor = make_executor(context, default=COMPOSED_EXECUTOR)
    nodes = []
    recorder_thread = None

    def add(node_class, parameters):
        node = node_class(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()])
        nodes.append(node)
        return node

    try:
        recorder = add(SessionRecorder, {"output": str(output), "topics": ["/parts/states"], "overwrite": True})
        recorder_thread = RecorderThread(recorder)  # the recorder needs message info, which EventsExecutor cannot pass
        add(PhysicsNode, {"scene": str(scene), "mode": mode, "use_clock_lockstep": True, "use_sim_time": True,
                          "replay_inputs": str(session)})
        # The player only drives the clock (one topic must play: the hand poses, under another name).
        player = add(BagPlayer, {"bag": str(session), "topics": ["/hand/pose"], "remap": ["/hand/pose:=/replay/hand_pose"],
                                 "lockstep": True, "lockstep_nodes": ["physics"], "start_paused": True})
        for node in nodes[1:]:
            executor.add_node(node)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and "/parts/states" not in recorder.recorded_topics:
            executor.spin_once(timeout_sec=0.01)
        player.playback_clock.resume()
        deadline = time.monotonic() + wall_timeout_s
        while context.ok() and not player.finished.is_set() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        settle_until = time.monotonic() + settle_s
        while time.monotonic() < settle_until:
            executor.spin_once(timeout_sec=0.01)
    finally:
        if recorder_thread is not None:
            recorder_thread.stop()
        for node in nodes[1:]:
            executor.remove_node(node)
        serve_queued_events(executor)
        for node in reversed(nodes):
            node.destroy_node()
        executor.shutdown()
        if own_context:
            rclpy.try_shutdown(context=context)


def part_state_series(path: Path) -> dict[int, dict[str, tuple]]:
    """Part positions and quaternions by header stamp [ns] of each recorded PartStateArray."""
    from rclpy.serialization import deserialize_message

    from virdas_msgs.msg import PartStateArray
    from virdas_ros.bag.reader import BagReader
    from virdas_ros.ros.conversions import time_to_ns

    series = {}
    for m in BagReader(path).messages(topics=["/parts/states"]):
        message = deserialize_message(m.data, PartStateArray)
        stamp_ns = time_to_ns(message.header.stamp)
        series[stamp_ns] = {p.name: (p.pose.position.x, p.pose.position.y, p.pose.position.z,
                                     p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                                     p.pose.orientation.w) for p in message.parts}
    return series


def compare_part_states(a: Path, b: Path) -> dict[str, float]:
    """Largest position difference [m] and count of stamps at which both recordings have states."""
    first, second = part_state_series(a), part_state_series(b)
    common = sorted(set(first) & set(second))
    worst = 0.0
    for stamp in common:
        for name, pose in first[stamp].items():
            if name in second[stamp]:
                worst = max(worst, float(np.linalg.norm(np.subtract(pose[:3], second[stamp][name][:3]))))
    return {"max_m": worst, "stamps": len(common)}


if __name__ == "__main__":
    from virdas_ros.cli.main import main

    sys.exit(main(["replay", *sys.argv[1:]]))
