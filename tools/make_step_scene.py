"""Make the shipped STEP example and its scene: scenes/cad/peg_in_block.step -> scenes/peg_in_block.yaml.

The STEP assembly is built with Open CASCADE (virdas_ros.cad.shapes) to the geometry of the
hand-made scenes/peg_in_hole.yaml: a 60 x 60 x 20 mm block with a 10.4 mm hole 10 mm deep, and a
10 mm steel peg 30 mm long standing beside it at x = 50 mm; the scene is then made by the same
code as `virdas scene from-step scenes/cad/peg_in_block.step -o scenes/peg_in_block.yaml --fixed block`.
    .venv/bin/python tools/make_step_scene.py [--out scenes]
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from virdas_ros.cad import shapes
from virdas_ros.cad.importer import ImportSettings, import_step
from virdas_ros.cad.occ import write_step

PEG_START_MM = (50.0, 0.0, 15.0)


def make_step(path: Path) -> Path:
    peg2world = np.eye(4)
    peg2world[:3, 3] = PEG_START_MM
    path.parent.mkdir(parents=True, exist_ok=True)
    write_step(path, [
        ("block", shapes.block_with_hole((60.0, 60.0, 20.0), hole_radius_mm=5.2, hole_depth_mm=10.0), np.eye(4), None),
        ("peg", shapes.cylinder(5.0, 30.0, (0.0, 0.0, -15.0)), peg2world, 7850.0),
    ], assembly_name="peg_in_block")
    # A fixed time stamp in the header, so that a regenerated file is identical.
    text = re.sub(r"(FILE_NAME\('[^']*',)'[^']*'", r"\1'2025-01-01T00:00:00'", path.read_text(encoding="utf-8"), count=1)
    path.write_text(text, encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "scenes")
    args = parser.parse_args(argv)
    step = make_step(args.out / "cad" / "peg_in_block.step")
    result = import_step(step, args.out / "peg_in_block.yaml", ImportSettings(fixed=("block",)))
    print(result.summary())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
