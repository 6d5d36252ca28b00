"""Entry point of the `virdas` command: dispatches to one module per subcommand.

Each subcommand module exposes ``add_parser(subparsers)``, which registers its
argparse parser and sets ``func`` on it to a callable ``(args) -> int`` returning
the exit code. Errors of the VirdasError family are printed as one line on stderr
(exit 2); nothing prints a traceback for bad input.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from virdas_ros.core.errors import VirdasError

# Subcommand modules, imported lazily so that `virdas analyze` never loads rclpy.
SUBCOMMAND_MODULES = {
    "topic": "virdas_ros.cli.topic",
    "analyze": "virdas_ros.cli.analyze",
    "bag": "virdas_ros.cli.bag",
    "run": "virdas_ros.cli.run",
    "demo": "virdas_ros.cli.demo",
    "replay": "virdas_ros.cli.replay",
    "scene": "virdas_ros.cli.scene",
    "view": "virdas_ros.cli.view",
    "constraint": "virdas_ros.cli.constraint",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="virdas",
        description="VIRDAS-ROS: physics-based virtual assembly on ROS 2 Jazzy.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    subparsers.required = True
    for name, module_name in SUBCOMMAND_MODULES.items():
        if only is not None and name != only:
            # Register a placeholder so that `virdas --help` lists every command
            # without importing them all.
            subparsers.add_parser(name, help=_summary(module_name), add_help=False)
            continue
        module = importlib.import_module(module_name)
        module.add_parser(subparsers)
    return parser


def _summary(module_name: str) -> str:
    try:
        module = importlib.import_module(module_name)
    except ImportError:
        return "(unavailable)"
    doc = (module.__doc__ or "").strip().splitlines()
    return doc[0] if doc else ""


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    first = next((a for a in argv if not a.startswith("-")), None)
    only = first if first in SUBCOMMAND_MODULES else None
    if only is None:
        parser = build_parser(only="")  # placeholders only: fast --help and usage
        if first is not None:
            parser.print_usage(sys.stderr)
            print(
                f"virdas: error: unknown command {first!r}; "
                f"choose from {', '.join(SUBCOMMAND_MODULES)}",
                file=sys.stderr,
            )
            return 2
    else:
        parser = build_parser(only=only)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except VirdasError as error:
        print(f"virdas {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
