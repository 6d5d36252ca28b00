"""DOF analysis of an assembly file: the joint of every constrained part pair."""

from __future__ import annotations

import argparse
import json
import math

from virdas_ros.core.relations import load_assembly_or_scene
from virdas_ros.core.dof import JointResult, Tolerances
from virdas_ros.core.errors import InputError

EPILOG = """\
Points, directions and normals are printed cleaned of round-off: a component
within 1e-12 of 0, 1 or -1 is written as exactly 0, 1 or -1 (the text output
and --json alike). The file schema is in docs/assembly-schema.md. Exit status:
0 when every pair is consistent, 1 when a pair has a conflict or an empty range
(reported, not an error), 2 for bad input (one error line on stderr)."""

# A computed unit vector comes out as [-1.0, 1.5e-15, 1.2e-15] on one CPU and [-1.0, 0.0, 0.0] on
# another; below this a component is read as the exact value it stands for.
ROUND_OFF = 1e-12
# The geometric entries of JointResult.to_dict() that are cleaned (points in metres, unit vectors).
GEOMETRY_KEYS = ("axis", "plane", "center", "relative")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "analyze", help=__doc__.splitlines()[0], description=__doc__, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", metavar="FILE", help="assembly YAML file")
    parser.add_argument("--json", action="store_true", help="print only JSON (a list, one object per part pair)")
    defaults = Tolerances()
    parser.add_argument("--tol-distance", type=float, default=defaults.distance_m, metavar="METRES",
                        help=f"a constraint holds within this distance (default {defaults.distance_m:g} m)")
    parser.add_argument("--tol-angle", type=float, default=defaults.angle_rad, metavar="RADIANS",
                        help=f"a constraint holds within this angle (default {defaults.angle_rad:g} rad)")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    tolerances = _tolerances(args.tol_distance, args.tol_angle)
    results = load_assembly_or_scene(args.file).analyze(tolerances)
    if args.json:
        print(json.dumps([clean_geometry(r.to_dict()) for r in results], indent=2))
    else:
        print(format_results(results, args.file))
    return 0 if all(r.ok for r in results) else 1


def _tolerances(distance_m: float, angle_rad: float) -> Tolerances:
    for label, value in (("--tol-distance", distance_m), ("--tol-angle", angle_rad)):
        if not math.isfinite(value) or value <= 0:
            raise InputError(f"{label}: expected a positive number, got {value}")
    return Tolerances(distance_m=distance_m, angle_rad=angle_rad,
                      consistency_distance_m=distance_m, consistency_angle_rad=angle_rad)


def format_results(results: list[JointResult], source: str) -> str:
    """Readable text: one block per part pair."""
    if not results:
        return f"{source}: no constraints, nothing to analyse"
    return "\n\n".join(_format_pair(r) for r in results)


def clean_round_off(values: list[float], tolerance: float = ROUND_OFF) -> list[float]:
    """``values`` with each component within ``tolerance`` of 0, 1 or -1 replaced by that value."""
    cleaned = []
    for value in values:
        for exact in (0.0, 1.0, -1.0):
            if abs(value - exact) <= tolerance:
                value = exact  # also turns -0.0 into 0.0
                break
        cleaned.append(value)
    return cleaned


def clean_geometry(data: dict) -> dict:
    """A pair's dictionary with its points, directions, normals and orientation cleaned of round-off."""
    cleaned = dict(data)
    for key in GEOMETRY_KEYS:
        if key not in data:
            continue
        entry = data[key]
        cleaned[key] = ({name: clean_round_off(vector) for name, vector in entry.items()}
                        if isinstance(entry, dict) else clean_round_off(entry))
    return cleaned


def _format_pair(result: JointResult) -> str:
    data = clean_geometry(result.to_dict())
    lines = [f"{result.parent} -> {result.child}: {result.joint}  "
             f"rotation {data['rotation']}  translation {data['translation']}  DOF {result.dof}"]
    if "axis" in data:
        lines.append(f"  axis      point {_vec(data['axis']['point'])} m, direction {_vec(data['axis']['direction'])}")
    if "plane" in data:
        lines.append(f"  plane     point {_vec(data['plane']['point'])} m, normal {_vec(data['plane']['normal'])}")
    if "center" in data:
        lines.append(f"  centre    {_vec(data['center'])} m")
    if "relative" in data:
        lines.append(f"  relative  position {_vec(data['relative']['position'])} m, "
                     f"orientation {_vec(data['relative']['orientation'])} (xyzw)")
    for key, unit in (("rotation", "rad"), ("translation", "m")):
        if key in data.get("limits", {}):
            low, high = data["limits"][key]
            lines.append(f"  {key + ' range':<9} [{low:.6g}, {high:.6g}] {unit}")
    strong = ", ".join(f"{n} ({m['rotation']} {m['translation']}, {m['dof']} DOF)" for n, m in data["constraints"].items())
    lines.append(f"  strong    {strong or 'none'}")
    if result.weak:
        lines.append(f"  weak      {', '.join(result.weak)} (positioning aids, not in the joint)")
    lines += [f"  {f.kind}: {f.message}" for f in result.findings]
    return "\n".join(lines)


def _vec(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"
