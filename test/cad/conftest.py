"""STEP files made with OCP for the importer's tests, written once per session (millimetres)."""

from pathlib import Path

import numpy as np
import pytest

from virdas_ros.cad import shapes
from virdas_ros.cad.occ import write_step


def placed(x_mm=0.0, y_mm=0.0, z_mm=0.0) -> np.ndarray:
    part2world = np.eye(4)
    part2world[:3, 3] = (x_mm, y_mm, z_mm)
    return part2world


@pytest.fixture(scope="session")
def step_files(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("step")
    files = {}

    def write(name, parts, assembly_name="assembly"):
        files[name] = write_step(folder / f"{name}.step", parts, assembly_name)

    write("box", [("box", shapes.box((20.0, 30.0, 40.0)), np.eye(4), None)], assembly_name=None)
    write("cylinder", [("rod", shapes.cylinder(5.0, 30.0, (0.0, 0.0, -15.0)), np.eye(4), 2700.0)], assembly_name=None)
    write("blind_hole", [("block", shapes.block_with_hole((60.0, 60.0, 20.0), 5.2, 10.0), np.eye(4), None)],
          assembly_name=None)
    # The peg seated in the blind hole: its centre 15 mm above the hole's bottom (z = 10 mm).
    peg = shapes.cylinder(5.0, 30.0, (0.0, 0.0, -15.0))
    write("seated", [("block", shapes.block_with_hole((60.0, 60.0, 20.0), 5.2, 10.0), np.eye(4), None),
                     ("peg", peg, placed(0.0, 0.0, 25.0), 7850.0)])
    # The peg standing beside the block, as the shipped example lays it out.
    write("beside", [("block", shapes.block_with_hole((60.0, 60.0, 20.0), 5.2, 10.0), np.eye(4), None),
                     ("peg", peg, placed(50.0, 0.0, 15.0), 7850.0)])
    # A pin through a through hole (no seat): a cylindrical joint.
    write("through", [("plate", shapes.block_with_hole((40.0, 40.0, 10.0), 4.1, 10.0), np.eye(4), None),
                      ("pin", shapes.cylinder(4.0, 40.0, (0.0, 0.0, -20.0)), placed(0.0, 0.0, 5.0), None)])
    # A shoulder pin in the through hole: its head on the plate's top face, a revolute joint.
    write("shoulder", [("plate", shapes.block_with_hole((40.0, 40.0, 10.0), 4.1, 10.0), np.eye(4), None),
                       ("pin", shapes.shoulder_peg(4.0, 8.0, 8.0, 5.0), placed(0.0, 0.0, 10.0), None)])
    # A ball in a spherical socket cut into a block's top face: a spherical joint.
    socket = shapes.cut(shapes.box((30.0, 30.0, 20.0), (-15.0, -15.0, 0.0)), shapes.sphere(6.0, (0.0, 0.0, 20.0)))
    write("ball", [("socket", socket, np.eye(4), None), ("ball", shapes.sphere(5.9), placed(0.0, 0.0, 20.0), None)])
    write("open_shell", [("lid", shapes.open_shell(), np.eye(4), None)], assembly_name=None)
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.gp import gp_Pnt

    edge = BRepBuilderAPI_MakeEdge(gp_Pnt(0, 0, 0), gp_Pnt(10, 0, 0)).Edge()
    write("wire_only", [("sketch", edge, np.eye(4), None)], assembly_name=None)
    return files
