"""Record, inspect, play, import and recover MCAP recordings (rosbag2-compatible), like `ros2 bag`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "bag", help="record, inspect, play, import and recover MCAP recordings, like `ros2 bag`",
        description="rosbag2-compatible MCAP recordings without rosbag2. Honours ROS_DOMAIN_ID.",
    )
    verbs = parser.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True

    info = verbs.add_parser("info", help="topics, types, counts, duration and rates of a recording")
    info.add_argument("file", type=Path)
    info.set_defaults(func=run_info)

    play = verbs.add_parser("play", help="publish a recording's topics on their recorded timing")
    play.add_argument("file", type=Path)
    play.add_argument("-r", "--rate", type=float, default=1.0, help="playback speed factor (default 1.0)")
    play.add_argument("-l", "--loop", action="store_true", help="start again at the end")
    play.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                      help="start S seconds after the recording's beginning")
    play.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="play only these topics")
    play.add_argument("--remap", "-m", nargs="+", action="extend", default=[], metavar="OLD:=NEW",
                      help="publish topic OLD as NEW")
    play.add_argument("--clock", nargs="?", type=float, const=40.0, default=0.0, metavar="HZ",
                      help="publish the bag time on /clock at HZ (default 40 when given)")
    play.add_argument("-d", "--delay", type=float, default=0.0, metavar="S",
                      help="wait S seconds before playing (lets subscribers discover the publishers)")
    play.add_argument("-p", "--start-paused", action="store_true",
                      help="start paused; resume with space, or the service ~/resume")
    play.set_defaults(func=run_play)

    record = verbs.add_parser("record", help="record topics of the running graph into an MCAP file")
    record.add_argument("topics", nargs="*", metavar="TOPIC")
    record.add_argument("-a", "--all", action="store_true", help="record every topic, also those that appear later")
    record.add_argument("-o", "--output", default="", metavar="FILE", help="output .mcap (default session_<time>.mcap)")
    record.add_argument("-e", "--exclude", default="", metavar="REGEX", help="do not record topics matching REGEX")
    record.add_argument("--include-hidden-topics", action="store_true")
    record.add_argument("--compression", choices=("lz4", "none"), default="lz4", help="chunk compression")
    record.add_argument("--chunk-size", type=int, default=256 * 1024, metavar="BYTES")
    record.add_argument("--flush-period", type=float, default=0.5, metavar="S",
                        help="close a chunk and flush at least this often: the most a crash can lose")
    record.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    record.set_defaults(func=run_record)

    importer = verbs.add_parser("import", help="turn a TUM or CSV trajectory (and a glove CSV) into a recording")
    importer.add_argument("input", type=Path, help="trajectory: .csv with a header, anything else TUM")
    importer.add_argument("-o", "--output", type=Path, required=True)
    importer.add_argument("--topic", default="/hand/pose")
    importer.add_argument("--frame-id", default="world")
    importer.add_argument("--position-unit", choices=("m", "cm", "mm"), default="m")
    importer.add_argument("--axis-convention", choices=("z_up", "y_up"), default="z_up")
    importer.add_argument("--time-offset", type=float, default=0.0, metavar="S",
                          help="add S seconds to every file time (file times are kept otherwise)")
    importer.add_argument("--glove", type=Path, default=None, metavar="CSV", help="also import a glove CSV")
    importer.add_argument("--glove-unit", choices=("rad", "deg"), default="rad")
    importer.add_argument("--overwrite", action="store_true")
    importer.set_defaults(func=run_import)

    recover = verbs.add_parser("recover", help="rewrite the readable part of a damaged recording as a complete file")
    recover.add_argument("input", type=Path)
    recover.add_argument("-o", "--output", type=Path, required=True)
    recover.add_argument("--overwrite", action="store_true")
    recover.set_defaults(func=run_recover)


def run_info(args: argparse.Namespace) -> int:
    from virdas_ros.bag.info import bag_info

    text, scan = bag_info(args.file)
    print(text)
    return 0 if scan.complete and not scan.problems else 1


def _ros_args(overrides: dict[str, object]) -> list:
    from rclpy.parameter import Parameter

    return [Parameter(name, value=value) for name, value in overrides.items()]


def run_play(args: argparse.Namespace) -> int:
    import rclpy

    from virdas_ros.bag.keyboard import keyboard_toggle
    from virdas_ros.nodes.bag_player import BagPlayer
    from virdas_ros.ros.node_main import run_node

    overrides = {"bag": str(args.file), "rate": args.rate, "loop": args.loop,
                 "start_offset_s": args.start_offset, "clock_hz": float(args.clock or 0.0),
                 "start_paused": args.start_paused, "delay_s": args.delay}
    if args.topics:
        overrides["topics"] = list(args.topics)
    if args.remap:
        overrides["remap"] = list(args.remap)
    players: list[BagPlayer] = []

    def make_player() -> BagPlayer:
        player = BagPlayer(parameter_overrides=_ros_args(overrides), on_finished=lambda: rclpy.try_shutdown())
        players.append(player)
        keyboard_toggle(player.toggle_paused)
        return player

    code = run_node(make_player, ["virdas"])
    if code or not players:
        return code
    player = players[0]
    for topic, reason in player.skipped_topics.items():
        print(f"virdas bag play: skipped {topic}: {reason}", file=sys.stderr)
    for problem in player.reader.problems:
        print(f"virdas bag play: warning: {problem}", file=sys.stderr)
    print(f"virdas bag play: published {player.published_count} messages", file=sys.stderr)
    if player.error:
        print(f"virdas bag play: error: {player.error}", file=sys.stderr)
        return 1
    return 0 if not player.reader.problems else 1


def run_record(args: argparse.Namespace) -> int:
    from virdas_ros.nodes.session_recorder import SessionRecorder, default_output_name
    from virdas_ros.ros.node_main import run_node

    output = args.output or default_output_name()
    overrides = {"output": output, "all": args.all, "exclude": args.exclude,
                 "include_hidden_topics": args.include_hidden_topics, "compression": args.compression,
                 "chunk_size_bytes": args.chunk_size, "flush_period_s": args.flush_period,
                 "overwrite": args.overwrite}
    if args.topics:
        overrides["topics"] = list(args.topics)
    recorders: list[SessionRecorder] = []

    def make_recorder() -> SessionRecorder:
        recorders.append(SessionRecorder(parameter_overrides=_ros_args(overrides)))
        return recorders[-1]

    code = run_node(make_recorder, ["virdas"])
    if recorders:
        writer = recorders[0].writer
        print(f"virdas bag record: {writer.message_count} messages on {len(writer.topics)} topics in {output}",
              file=sys.stderr)
    return code


def run_import(args: argparse.Namespace) -> int:
    from virdas_ros.bag.importer import import_recording

    count = import_recording(args.input, args.output, topic=args.topic, frame_id=args.frame_id,
                             position_unit=args.position_unit, axis_convention=args.axis_convention,
                             time_offset_s=args.time_offset, glove_path=args.glove, glove_unit=args.glove_unit,
                             overwrite=args.overwrite)
    print(f"wrote {count} messages to {args.output}")
    return 0


def run_recover(args: argparse.Namespace) -> int:
    from virdas_ros.bag.info import bag_info
    from virdas_ros.bag.recover import recover

    result = recover(args.input, args.output, overwrite=args.overwrite)
    for problem in result.problems:
        print(f"virdas bag recover: {problem}", file=sys.stderr)
    _, scan = bag_info(args.output)
    print(f"recovered {scan.message_count} messages on {len(scan.topics)} topics "
          f"({result.readable_bytes} of {result.file_bytes} input bytes readable) into {args.output}")
    return 0
