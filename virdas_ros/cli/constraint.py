"""Edit the assembly relations of a running graph: list, add, remove, mark weak or strong."""

from __future__ import annotations

import argparse
import math
import sys
import time

from virdas_ros.core.errors import InputError, VirdasError
from virdas_ros.ros.dds_profile import use_graph_dds_profile

DEFAULT_SERVICE = "/assembly/edit_constraint"
DEFAULT_TIMEOUT_S = 5.0
CONSTRAINT_TYPES = ("mate", "align", "insert", "coincident", "point_on_plane", "point_on_line", "line_on_plane", "parallel")

EPILOG = """\
examples (scenes/hinge_slider.yaml running, e.g. `virdas run scenes/hinge_slider.yaml`):
  virdas constraint list
  virdas constraint weak door_on_shoulder        # the door may slide up its pin (cylindrical)
  virdas constraint strong door_on_shoulder      # a revolute hinge again
  virdas constraint remove slider_guided
  virdas constraint add slider_guided mate rail_side slider_guide
  virdas constraint add stop mate rail_top slider_bottom --translation-range-m -0.02 0.02

A request is refused (exit status 1, the reason on stderr) when it names an unknown relation,
feature or part, or when the DOF analysis finds it inconsistent with the pair's other relations;
nothing changes then. With no graph answering within --timeout the exit status is 2. Every
request and its outcome is published on /assembly/constraint_requests (and so recorded with the
session). Honours ROS_DOMAIN_ID like any ROS 2 process.
"""


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "constraint", help="list, add, remove, or mark weak/strong the relations of a running graph",
        description="Edit the assembly relations (constraints) of a running graph's constraint manager. "
        "The joints are re-derived and republished on /assembly/joint_specs.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = parser.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True

    def common(verb_parser) -> None:
        verb_parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                                 help=f"seconds to wait for the graph to answer (default {DEFAULT_TIMEOUT_S:g})")
        verb_parser.add_argument("--service", default=DEFAULT_SERVICE, metavar="NAME",
                                 help=f"the constraint manager's service (default {DEFAULT_SERVICE})")
        verb_parser.set_defaults(func=run)

    common(verbs.add_parser("list", help="the relations (weak or strong, captured or not) and the joints"))
    add = verbs.add_parser("add", help="add a relation between two features of the scene",
                           description="Add a relation between two features the scene defines (by name). "
                           "Feature A's part is the parent of the joint.")
    add.add_argument("name", help="name of the new relation (unique)")
    add.add_argument("type", choices=CONSTRAINT_TYPES, metavar="TYPE", help=f"one of {', '.join(CONSTRAINT_TYPES)}")
    add.add_argument("feature_a", help="feature on the parent part")
    add.add_argument("feature_b", help="feature on the child part")
    add.add_argument("--part-a", default="", help="check that feature A is on this part")
    add.add_argument("--part-b", default="", help="check that feature B is on this part")
    add.add_argument("--offset-m", type=float, default=0.0, metavar="M",
                     help="signed offset along the plane normal [m] (mate, align, point_on_plane, line_on_plane)")
    add.add_argument("--weak", action="store_true", help="a positioning aid only: takes no part in the joint")
    add.add_argument("--rotation-range-rad", type=float, nargs=2, metavar=("MIN", "MAX"),
                     help="rotation limits about the joint axis [rad], from where the joint is derived")
    add.add_argument("--translation-range-m", type=float, nargs=2, metavar=("MIN", "MAX"),
                     help="translation limits along the joint axis [m], from where the joint is derived")
    common(add)
    for verb, what in (("remove", "remove a relation"), ("weak", "mark a relation weak (positioning aid only)"),
                       ("strong", "mark a relation strong (it takes part in the joint)")):
        verb_parser = verbs.add_parser(verb, help=what)
        verb_parser.add_argument("name", help="the relation's name (see `virdas constraint list`)")
        common(verb_parser)


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from virdas_msgs.srv import EditConstraint

    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise InputError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    request = EditConstraint.Request(operation=args.verb)
    request.constraint.name = getattr(args, "name", "")
    if args.verb == "add":
        request.constraint.type = args.type
        request.constraint.feature_a, request.constraint.feature_b = args.feature_a, args.feature_b
        request.constraint.part_a, request.constraint.part_b = args.part_a, args.part_b
        request.constraint.offset_m = args.offset_m
        request.constraint.weak = args.weak
        request.rotation_range_rad = list(args.rotation_range_rad or [])
        request.translation_range_m = list(args.translation_range_m or [])

    context = Context()
    use_graph_dds_profile()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("virdas_constraint", context=context, start_parameter_services=False)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        client = node.create_client(EditConstraint, args.service)
        deadline = time.monotonic() + args.timeout
        while not client.service_is_ready():
            if time.monotonic() >= deadline:
                raise VirdasError(f"no constraint manager answers on {args.service} within {args.timeout:g} s "
                                  "(is a graph running, on this ROS_DOMAIN_ID?)")
            executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() >= deadline:
                raise VirdasError(f"the constraint manager on {args.service} did not reply within {args.timeout:g} s")
            executor.spin_once(timeout_sec=0.05)
        response = future.result()
    finally:
        rclpy.try_shutdown(context=context)
    if not response.accepted:
        print(f"virdas constraint {args.verb}: refused: {response.reason}", file=sys.stderr)
        return 1
    if args.verb == "list":
        print(format_listing(response))
    else:
        print(response.reason)
    return 0


def format_listing(response) -> str:
    """The relations and joints of an EditConstraint reply as a readable table."""
    active = set(response.active)
    lines = [f"relations ({len(response.constraints)}):"]
    for c in response.constraints:
        state = ("weak" if c.weak else "strong") + (", captured" if c.name in active else "")
        offset = f", offset {c.offset_m * 1000.0:g} mm" if c.offset_m else ""
        lines.append(f"  {c.name}: {c.type} {c.part_a}.{c.feature_a} -> {c.part_b}.{c.feature_b} ({state}{offset})")
    lines.append(f"joints ({len(response.joints)}):")
    for j in response.joints:
        ranges = []
        if math.isfinite(j.rotation_lower_rad) or math.isfinite(j.rotation_upper_rad):
            ranges.append(f"rotation [{math.degrees(j.rotation_lower_rad):.4g}, {math.degrees(j.rotation_upper_rad):.4g}] deg")
        if math.isfinite(j.translation_lower_m) or math.isfinite(j.translation_upper_m):
            ranges.append(f"translation [{j.translation_lower_m * 1000.0:.4g}, {j.translation_upper_m * 1000.0:.4g}] mm")
        weak = f", weak {', '.join(j.weak_constraints)}" if j.weak_constraints else ""
        lines.append(f"  {j.name}: {j.type} ({j.dof} DOF; {', '.join(ranges) or 'unlimited'}; "
                     f"from {', '.join(j.constraints)}{weak})")
    return "\n".join(lines)
