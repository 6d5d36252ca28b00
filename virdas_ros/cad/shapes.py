"""Solids made with Open CASCADE for examples and tests (millimetres): boxes, cylinders, holes, shoulders, balls."""

from __future__ import annotations

import numpy as np

from OCP.BRepAlgoAPI import BRepAlgoAPI_Cut, BRepAlgoAPI_Fuse
from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_Sewing
from OCP.BRepPrimAPI import BRepPrimAPI_MakeBox, BRepPrimAPI_MakeCylinder, BRepPrimAPI_MakeSphere
from OCP.gp import gp_Ax2, gp_Dir, gp_Pln, gp_Pnt
from OCP.TopoDS import TopoDS_Shape


def box(size_mm, corner_mm=None) -> TopoDS_Shape:
    """A box of edge lengths ``size_mm``; by default centred on the origin."""
    size = np.asarray(size_mm, dtype=float)
    corner = -0.5 * size if corner_mm is None else np.asarray(corner_mm, dtype=float)
    return BRepPrimAPI_MakeBox(gp_Pnt(*corner), *size).Shape()


def cylinder(radius_mm: float, height_mm: float, base_mm=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0)) -> TopoDS_Shape:
    """A cylinder from ``base_mm`` along ``axis``."""
    return BRepPrimAPI_MakeCylinder(gp_Ax2(gp_Pnt(*base_mm), gp_Dir(*axis)), radius_mm, height_mm).Shape()


def sphere(radius_mm: float, center_mm=(0.0, 0.0, 0.0)) -> TopoDS_Shape:
    return BRepPrimAPI_MakeSphere(gp_Pnt(*center_mm), radius_mm).Shape()


def cut(shape: TopoDS_Shape, tool: TopoDS_Shape) -> TopoDS_Shape:
    return BRepAlgoAPI_Cut(shape, tool).Shape()


def fuse(shape: TopoDS_Shape, tool: TopoDS_Shape) -> TopoDS_Shape:
    return BRepAlgoAPI_Fuse(shape, tool).Shape()


def block_with_hole(size_mm=(60.0, 60.0, 20.0), hole_radius_mm: float = 5.2, hole_depth_mm: float = 10.0) -> TopoDS_Shape:
    """A block standing on z = 0 (centred in x, y) with a hole down from its top face along z.

    ``hole_depth_mm`` at least the block's height makes a through hole.
    """
    sx, sy, sz = size_mm
    block = box(size_mm, (-sx / 2, -sy / 2, 0.0))
    through = hole_depth_mm >= sz
    bottom = -1.0 if through else sz - hole_depth_mm
    return cut(block, cylinder(hole_radius_mm, sz - bottom + 1.0, (0.0, 0.0, bottom)))


def shoulder_peg(pin_radius_mm: float, pin_length_mm: float, head_radius_mm: float, head_length_mm: float) -> TopoDS_Shape:
    """A pin below a wider head; the shoulder (the head's underside) at z = 0, the pin along -z."""
    pin = cylinder(pin_radius_mm, pin_length_mm + 1.0, (0.0, 0.0, -pin_length_mm))
    head = cylinder(head_radius_mm, head_length_mm, (0.0, 0.0, 0.0))
    return fuse(pin, head)


def open_shell(size_mm: float = 10.0) -> TopoDS_Shape:
    """Five faces of a cube sewn into a shell with one side open (no solid)."""
    sewing = BRepBuilderAPI_Sewing()
    half = size_mm / 2
    for normal, offset in (((0, 0, 1), half), ((0, 0, -1), half), ((1, 0, 0), half), ((-1, 0, 0), half), ((0, 1, 0), half)):
        origin = gp_Pnt(*(np.asarray(normal, dtype=float) * offset))
        sewing.Add(BRepBuilderAPI_MakeFace(gp_Pln(origin, gp_Dir(*normal)), -half, half, -half, half).Face())
    sewing.Perform()
    return sewing.SewedShape()
