"""Collision shapes for parts from STEP: a primitive or the hull for convex solids, B-rep cut pieces for concave ones.

A concave solid is cut by Open CASCADE's splitter along the planes of its own planar faces and
along half-planes through the axis of each hole (``sectors`` of them), and neighbouring pieces
are merged again while their union stays convex. Each piece's convex hull is a collision mesh
of a ``compound``; a hull over a sector of a hole wall fills the hole by the chord sag
r (1 - cos(pi / sectors)) at most, which ``CollisionChoice.hole_sag_m`` records.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from virdas_ros.cad.brep import SolidAnalysis, face_triangles, mesh_solid
from virdas_ros.cad.occ import MM_TO_M

from OCP.BRepAlgoAPI import BRepAlgoAPI_Splitter
from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace
from OCP.BRepGProp import BRepGProp
from OCP.GProp import GProp_GProps
from OCP.gp import gp_Ax3, gp_Dir, gp_Pln, gp_Pnt
from OCP.OCP.collections import List_TopoDS_Shape
from OCP.TopAbs import TopAbs_FACE, TopAbs_SOLID
from OCP.TopExp import TopExp_Explorer
from OCP.TopoDS import TopoDS, TopoDS_Shape

# A solid is convex when its volume is within this fraction of its hull's (tessellation noise).
CONVEX_VOLUME_REL = 1e-3
DEFAULT_SECTORS = 16
# PyBullet pads a convex mesh shape by a collision margin of 1 mm (measured: a box resting on a
# 10 mm mesh plate settles 0.99 mm high); the pieces are shrunk by it so that the padded shape
# is the solid again. A piece's faces on a hole's radial cuts are not shrunk: a sector is only
# about 2 mm wide at the hole's wall and would vanish, and padding into a neighbour is harmless.
PYBULLET_MESH_MARGIN_M = 1e-3


@dataclass
class CollisionChoice:
    """The collision shape chosen for a part: the scene's ``collision`` entry (part units) and why.

    ``pieces_m``: for a decomposition, the vertices [m, part frame] of each convex piece.
    ``overfill_rel``: summed hull volume over the solid's volume, minus 1.
    """

    entry: dict
    method: str
    reason: str
    pieces_m: list[np.ndarray] = field(default_factory=list)
    overfill_rel: float = 0.0
    hole_sag_m: float = 0.0


def choose_collision(solid: TopoDS_Shape, analysis: SolidAnalysis, unit_m: float,
                     sectors: int = DEFAULT_SECTORS) -> CollisionChoice:
    """A collision shape for one solid; lengths in the entry are in ``unit_m`` metres per unit."""
    mesh = analysis.mesh
    hull_volume = float(mesh.convex_hull.volume)
    if analysis.volume_m3 >= (1.0 - CONVEX_VOLUME_REL) * hull_volume:
        primitive = _primitive(analysis, unit_m)
        if primitive is not None:
            return primitive
        return CollisionChoice({"shape": "hull"}, "hull", "convex solid",
                               overfill_rel=hull_volume / analysis.volume_m3 - 1.0)
    pieces, sag_m = decompose(solid, analysis, sectors)
    volume = sum(ConvexHull(p).volume for p in pieces)
    holes = [(f.point, f.unit) for f in analysis.features if f.kind == "axis" and f.role == "hole"]
    pieces = [shrink_piece(p, PYBULLET_MESH_MARGIN_M, holes) for p in pieces]
    return CollisionChoice({"shape": "compound"}, "brep_pieces",
                           f"concave solid (volume {analysis.volume_m3 / hull_volume:.3f} of its hull): "
                           f"{len(pieces)} convex pieces cut along its faces' planes and {sectors} half-planes per hole",
                           pieces, volume / analysis.volume_m3 - 1.0, sag_m)


def _round(values, unit_m: float) -> list[float]:
    return [round(float(v) / unit_m, 9) + 0.0 for v in np.atleast_1d(values)]


def _primitive(analysis: SolidAnalysis, unit_m: float) -> CollisionChoice | None:
    """The exact primitive of a box, a cylinder along part z or a sphere, read off its faces."""
    counts = analysis.face_counts()
    faces = analysis.faces
    z = np.array([0.0, 0.0, 1.0])
    if counts == {"plane": 6}:
        normals = np.array([f.normal for f in faces])
        if np.all(np.isclose(np.abs(normals).max(axis=1), 1.0, atol=1e-12)):
            lower, upper = analysis.mesh.bounds
            return CollisionChoice({"shape": "box", "size": _round(upper - lower, unit_m),
                                    "center": _round(0.5 * (lower + upper), unit_m)}, "box",
                                   "box faces aligned with the part axes")
    if counts == {"plane": 2, "cylinder": 1}:
        cylinder = next(f for f in faces if f.kind == "cylinder")
        axis_point, axis_direction = cylinder.axis()
        if cylinder.convex and abs(abs(axis_direction @ z) - 1.0) < 1e-12:
            lower, upper = analysis.mesh.bounds
            center = np.array([axis_point[0], axis_point[1], 0.5 * (lower[2] + upper[2])])
            return CollisionChoice({"shape": "cylinder", "radius": _round(cylinder.radius_m, unit_m)[0],
                                    "height": _round(upper[2] - lower[2], unit_m)[0],
                                    "center": _round(center, unit_m)}, "cylinder",
                                   "a cylinder along part z with two end faces")
    if counts == {"sphere": 1} and faces[0].convex:
        return CollisionChoice({"shape": "sphere", "radius": _round(faces[0].radius_m, unit_m)[0],
                                "center": _round(faces[0].center, unit_m)}, "sphere", "a sphere")
    return None


def _big_face(origin_mm: np.ndarray, normal: np.ndarray, x_direction: np.ndarray, u_range, v_range) -> TopoDS_Shape:
    plane = gp_Pln(gp_Ax3(gp_Pnt(*origin_mm), gp_Dir(*normal), gp_Dir(*x_direction)))
    return BRepBuilderAPI_MakeFace(plane, u_range[0], u_range[1], v_range[0], v_range[1]).Face()


def _any_perpendicular(direction: np.ndarray) -> np.ndarray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    perpendicular = np.cross(direction, helper)
    return perpendicular / np.linalg.norm(perpendicular)


def decompose(solid: TopoDS_Shape, analysis: SolidAnalysis, sectors: int) -> tuple[list[np.ndarray], float]:
    """Convex pieces (vertex arrays [m], part frame) of a concave solid, and the largest hole sag [m]."""
    mm = 1.0 / MM_TO_M
    size_mm = float(np.linalg.norm(analysis.mesh.extents)) * mm * 2.0 + 1.0
    tools = List_TopoDS_Shape()
    for feature in analysis.features:
        if feature.kind == "plane":
            normal = feature.unit
            tools.Append(_big_face(feature.point * mm, normal, _any_perpendicular(normal),
                                   (-size_mm, size_mm), (-size_mm, size_mm)))
    sag_m = 0.0
    for feature in analysis.features:
        if feature.kind == "axis" and feature.role == "hole":
            axis = feature.unit
            start = _any_perpendicular(axis)
            for k in range(sectors):
                angle = 2.0 * np.pi * k / sectors
                radial = np.cos(angle) * start + np.sin(angle) * np.cross(axis, start)
                normal = np.cross(radial, axis)
                # A half-plane from the axis outwards: u along ``radial``, v along the axis.
                tools.Append(_big_face(feature.point * mm, normal, radial, (0.0, size_mm), (-size_mm, size_mm)))
            sag_m = max(sag_m, feature.radius_m * (1.0 - np.cos(np.pi / sectors)))
    arguments = List_TopoDS_Shape()
    arguments.Append(solid)
    splitter = BRepAlgoAPI_Splitter()
    splitter.SetArguments(arguments)
    splitter.SetTools(tools)
    splitter.Build()
    pieces: list[tuple[np.ndarray, float]] = []
    explorer = TopExp_Explorer(splitter.Shape(), TopAbs_SOLID)
    while explorer.More():
        piece = TopoDS.Solid(explorer.Current())
        properties = GProp_GProps()
        BRepGProp.VolumeProperties_s(piece, properties)
        mesh_solid(piece, 1e-3 * size_mm + 1e-4, 0.2)
        points = _piece_points(piece)
        if len(points) >= 4 and properties.Mass() > 0:
            pieces.append((points * MM_TO_M, properties.Mass() * MM_TO_M ** 3))
        explorer.Next()
    return _merge_convex(pieces), sag_m


def _piece_points(piece: TopoDS_Shape) -> np.ndarray:
    points = []
    explorer = TopExp_Explorer(piece, TopAbs_FACE)
    while explorer.More():
        nodes, _ = face_triangles(TopoDS.Face(explorer.Current()))
        points.append(nodes)
        explorer.Next()
    return np.unique(np.round(np.concatenate(points), 9), axis=0)


def _merge_convex(pieces: list[tuple[np.ndarray, float]]) -> list[np.ndarray]:
    """Greedily merge pieces whose union's hull adds no more than the tessellation noise."""
    pieces = list(pieces)
    merged = True
    while merged and len(pieces) > 1:
        merged = False
        for i in range(len(pieces)):
            for j in range(i + 1, len(pieces)):
                points = np.concatenate([pieces[i][0], pieces[j][0]])
                volume = pieces[i][1] + pieces[j][1]
                hull = ConvexHull(points)
                own = ConvexHull(pieces[i][0]).volume + ConvexHull(pieces[j][0]).volume
                # Accept when the union's hull is no bigger than the two hulls (they touch, no gap).
                if hull.volume <= own + CONVEX_VOLUME_REL * volume:
                    pieces[i] = (points[hull.vertices], volume)
                    del pieces[j]
                    merged = True
                    break
            if merged:
                break
    return [np.asarray(p[0]) for p in pieces]


def shrink_piece(points_m: np.ndarray, margin_m: float, axes: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The vertices of a convex piece with its faces moved inwards by ``margin_m``, except faces
    containing one of ``axes`` (point, direction); the piece unchanged if it is too thin for that."""
    from scipy.spatial import HalfspaceIntersection

    equations = np.unique(np.round(ConvexHull(points_m).equations, 12), axis=0)  # n . x + d <= 0 inside
    shrunk = equations.copy()
    for row in shrunk:
        normal, offset = row[:3], row[3]
        radial = any(abs(normal @ direction) < 1e-9 and abs(normal @ point + offset) < 1e-9 for point, direction in axes)
        if not radial:
            row[3] = offset + margin_m
    interior = points_m.mean(axis=0)
    if np.any(shrunk[:, :3] @ interior + shrunk[:, 3] >= -1e-9):
        return points_m
    try:
        vertices = HalfspaceIntersection(shrunk, interior).intersections
    except Exception:  # noqa: BLE001 - qhull on a degenerate piece: keep the piece as it is
        return points_m
    return np.unique(np.round(vertices, 12), axis=0) if len(vertices) >= 4 else points_m


def piece_mesh(points_m: np.ndarray) -> trimesh.Trimesh:
    """The convex hull of a piece's vertices, as a mesh [m]."""
    return trimesh.Trimesh(points_m).convex_hull
