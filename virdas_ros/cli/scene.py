"""Scene tools: `virdas scene from-step` makes a scene from a STEP assembly or part file."""

from __future__ import annotations

import argparse
from pathlib import Path

EPILOG = """\
One part per solid (per assembly component, at its placement); mass, centre of mass and inertia
from the B-rep and the STEP material density, else --density; plane, axis and point features
from planar, cylindrical and spherical faces; suggested insert, mate and spherical relations
between parts; a primitive, hull or convex pieces as each part's collision shape. Meshes are
written to meshes/<scene name>/ beside the scene. See docs/scene-format.md, "Parts from STEP".
Exit status: 0 written, 2 bad input (one error line on stderr)."""


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("scene", help=__doc__.splitlines()[0], description=__doc__)
    actions = parser.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    step = actions.add_parser("from-step", help="make a scene (YAML and meshes) from a STEP file", epilog=EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    step.add_argument("step", metavar="STEP_FILE", type=Path, help="STEP (ISO 10303-21) assembly or part file")
    step.add_argument("-o", "--output", type=Path, required=True, metavar="SCENE_YAML", help="scene file to write")
    step.add_argument("--density", type=float, default=7850.0, metavar="KG_M3",
                      help="density of parts without STEP material data (default 7850, steel)")
    step.add_argument("--units", default="mm", help="length unit of the written meshes and part geometry (default mm)")
    step.add_argument("--relations", default="all", choices=("all", "none"),
                      help="write the suggested relations (all, default) or none")
    step.add_argument("--fixed", action="append", default=[], metavar="PART", help="make this part fixed (repeatable)")
    step.add_argument("--lead-in", type=float, default=0.02, metavar="METRES",
                      help="a hole's insert is captured this far beyond its ends along its axis (default 0.02)")
    step.add_argument("--no-ground", action="store_true", help="write the scene without a ground plane")
    step.set_defaults(func=run_from_step)
    return parser


def run_from_step(args: argparse.Namespace) -> int:
    from virdas_ros.cad.importer import ImportSettings, import_step

    settings = ImportSettings(density_kg_m3=args.density, units=args.units, relations=args.relations,
                              fixed=tuple(args.fixed), lead_in_m=args.lead_in, ground=not args.no_ground)
    result = import_step(args.step, args.output, settings)
    print(result.summary())
    return 0
