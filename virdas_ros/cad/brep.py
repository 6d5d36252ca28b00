"""B-rep analysis of one solid: face types with exact parameters, features, mass properties, tessellation.

Input geometry is in Open CASCADE's millimetres; everything returned is in metres (part frame)
and SI units. Planar faces become plane features (outward normal, capture radius from the
face's extent), cylindrical faces axis features (hole or pin from the face orientation),
spherical faces point features (ball or socket). Cones and tori are classified and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import trimesh

from virdas_ros.cad.occ import MM_TO_M
from virdas_ros.core.errors import CadError

from OCP.BRep import BRep_Tool
from OCP.BRepAdaptor import BRepAdaptor_Surface
from OCP.BRepGProp import BRepGProp, BRepGProp_Face
from OCP.BRepMesh import BRepMesh_IncrementalMesh
from OCP.BRepTools import BRepTools
from OCP.GeomAbs import (
    GeomAbs_Cone, GeomAbs_Cylinder, GeomAbs_Plane, GeomAbs_Sphere, GeomAbs_Torus,
)
from OCP.GProp import GProp_GProps
from OCP.gp import gp_Pnt, gp_Vec
from OCP.OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as ShapeMap
from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_REVERSED
from OCP.TopExp import TopExp, TopExp_Explorer
from OCP.TopLoc import TopLoc_Location
from OCP.TopoDS import TopoDS, TopoDS_Shape

SURFACE_KINDS = {GeomAbs_Plane: "plane", GeomAbs_Cylinder: "cylinder", GeomAbs_Cone: "cone",
                 GeomAbs_Sphere: "sphere", GeomAbs_Torus: "torus"}
# Faces of one surface (a cylinder split at a seam, a plane cut in two) are one feature when
# their parameters agree within these.
SAME_DISTANCE_MM = 1e-6
SAME_ANGLE_RAD = 1e-9
# An axis feature needs at least half a turn of cylinder: a fillet or a round is no axis.
MIN_AXIS_COVERAGE_RAD = np.pi - 1e-6


@dataclass
class Face:
    """One B-rep face: ``kind`` (plane, cylinder, cone, sphere, torus, other), exact parameters [m].

    ``normal`` (plane: outward unit normal); ``axis_point``/``axis_direction`` (cylinder, cone,
    torus); ``center`` (sphere, torus); ``radius_m`` (cylinder, sphere; torus: major);
    ``minor_radius_m`` (torus); ``semi_angle_rad`` (cone); ``convex``: the material is inside the
    surface (pin, ball) rather than outside it (hole, socket); ``area_m2``; ``edges``: indices
    into the solid's edge map, for adjacency.
    """

    index: int
    kind: str
    area_m2: float
    edges: frozenset[int]
    normal: np.ndarray | None = None
    point: np.ndarray | None = None
    axis_point: np.ndarray | None = None
    axis_direction: np.ndarray | None = None
    center: np.ndarray | None = None
    radius_m: float | None = None
    minor_radius_m: float | None = None
    semi_angle_rad: float | None = None
    convex: bool | None = None
    u_span_rad: float = 0.0
    nodes_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def plane(self) -> tuple[np.ndarray, np.ndarray]:
        """``point`` and ``normal`` of a plane face."""
        return _given(self, self.point, "point"), _given(self, self.normal, "normal")

    def axis(self) -> tuple[np.ndarray, np.ndarray]:
        """``axis_point`` and ``axis_direction`` of a cylinder, cone or torus face."""
        return _given(self, self.axis_point, "axis point"), _given(self, self.axis_direction, "axis direction")

    def sphere(self) -> tuple[np.ndarray, float]:
        """``center`` and ``radius_m`` of a sphere face."""
        return _given(self, self.center, "center"), _given(self, self.radius_m, "radius")

    def radius(self) -> float:
        """``radius_m`` of a cylinder, sphere or torus face."""
        return _given(self, self.radius_m, "radius")


_Value = TypeVar("_Value")


def _given(face: Face, value: _Value | None, what: str) -> _Value:
    if value is None:
        raise CadError(f"{face.kind} face {face.index} has no {what}")
    return value


@dataclass
class BrepFeature:
    """A feature read off the B-rep, part frame [m]: kind plane/axis/point and the faces it came from.

    ``role``: plane features ``face``; axes ``hole`` or ``pin``; points ``ball`` or ``socket``.
    ``extent_m``: axes only, the axial range [t0, t1] of the cylinder along ``direction`` from
    ``point``; ``ends``: axes only, plane feature name -> +1 or -1, the sign of ``direction`` in
    which the cylinder runs away from that adjacent end plane.
    """

    name: str
    part: str
    kind: str
    role: str
    point: np.ndarray
    direction: np.ndarray | None
    radius_m: float | None
    capture_radius_m: float | None
    faces: tuple[int, ...]
    area_m2: float = 0.0
    extent_m: tuple[float, float] | None = None
    ends: dict[str, int] = field(default_factory=dict)

    @property
    def unit(self) -> np.ndarray:
        """``direction`` of an axis or a plane feature."""
        return self._given(self.direction, "direction")

    @property
    def radius(self) -> float:
        """``radius_m`` of an axis or a point feature."""
        return self._given(self.radius_m, "radius")

    @property
    def extent(self) -> tuple[float, float]:
        """``extent_m`` of an axis feature."""
        return self._given(self.extent_m, "axial extent")

    def _given(self, value: _Value | None, what: str) -> _Value:
        if value is None:
            raise CadError(f"{self.kind} feature {self.name!r} has no {what}")
        return value


@dataclass
class SolidAnalysis:
    """What the B-rep of one solid gives: faces, features, mass properties per unit density, mesh [m]."""

    faces: list[Face]
    features: list[BrepFeature]
    volume_m3: float
    com_m: np.ndarray
    inertia_per_density_m5: np.ndarray
    mesh: trimesh.Trimesh

    def face_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for face in self.faces:
            counts[face.kind] = counts.get(face.kind, 0) + 1
        return counts


def _vec(p) -> np.ndarray:
    return np.array([p.X(), p.Y(), p.Z()], dtype=float)


def canonical_direction(direction: np.ndarray) -> np.ndarray:
    """The sign of a line direction made deterministic: its largest component positive."""
    direction = np.asarray(direction, dtype=float)
    direction = direction / np.linalg.norm(direction)
    return direction if direction[int(np.argmax(np.abs(direction)))] > 0 else -direction


def mesh_solid(shape: TopoDS_Shape, linear_deflection_mm: float, angular_deflection_rad: float) -> None:
    BRepMesh_IncrementalMesh(shape, linear_deflection_mm, False, angular_deflection_rad, True)


def face_triangles(face) -> tuple[np.ndarray, np.ndarray]:
    """A meshed face's nodes [mm] and triangles (outward winding: reversed faces flipped)."""
    location = TopLoc_Location()
    triangulation = BRep_Tool.Triangulation_s(face, location)
    if triangulation is None:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    transform = location.Transformation()
    nodes = np.array([_vec(triangulation.Node(i).Transformed(transform)) for i in range(1, triangulation.NbNodes() + 1)])
    triangles = np.array([triangulation.Triangle(i).Get() for i in range(1, triangulation.NbTriangles() + 1)], dtype=int) - 1
    if face.Orientation() == TopAbs_REVERSED:
        triangles = triangles[:, [0, 2, 1]]
    return nodes, triangles


def analyze_solid(solid: TopoDS_Shape, part: str, lead_in_m: float = 0.02,
                  linear_deflection_mm: float | None = None, angular_deflection_rad: float = 0.2) -> SolidAnalysis:
    """Faces, features, mass properties and mesh of ``solid`` (part frame, mm) named ``part``.

    ``lead_in_m``: how far beyond a hole's ends, along its axis, an insert may be captured
    (the hole feature's capture radius is half its depth plus this).
    """
    properties = GProp_GProps()
    BRepGProp.VolumeProperties_s(solid, properties)
    volume_mm3 = properties.Mass()
    com_mm = _vec(properties.CentreOfMass())
    inertia = properties.MatrixOfInertia()
    inertia_mm5 = np.array([[inertia.Value(r, c) for c in (1, 2, 3)] for r in (1, 2, 3)])
    if linear_deflection_mm is None:
        linear_deflection_mm = 1e-3 * _bounding_diagonal_mm(solid) + 1e-4
    mesh_solid(solid, linear_deflection_mm, angular_deflection_rad)
    edge_map = ShapeMap()
    TopExp.MapShapes_s(solid, TopAbs_EDGE, edge_map)
    faces: list[Face] = []
    vertices: list[np.ndarray] = []
    triangles: list[np.ndarray] = []
    explorer = TopExp_Explorer(solid, TopAbs_FACE)
    while explorer.More():
        face = TopoDS.Face(explorer.Current())
        nodes_mm, local_triangles = face_triangles(face)
        triangles.append(local_triangles + sum(len(v) for v in vertices))
        vertices.append(nodes_mm)
        faces.append(_classify(face, len(faces), edge_map, nodes_mm))
        explorer.Next()
    mesh = trimesh.Trimesh(np.concatenate(vertices) * MM_TO_M, np.concatenate(triangles), process=False)
    mesh.merge_vertices(digits_vertex=12)
    features = _features(faces, part, lead_in_m)
    return SolidAnalysis(faces, features, volume_mm3 * MM_TO_M ** 3, com_mm * MM_TO_M,
                         inertia_mm5 * MM_TO_M ** 5, mesh)


def _bounding_diagonal_mm(shape: TopoDS_Shape) -> float:
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    box = Bnd_Box()
    BRepBndLib.Add_s(shape, box)
    return float(np.linalg.norm(_vec(box.CornerMax()) - _vec(box.CornerMin())))


def _classify(face, index: int, edge_map, nodes_mm: np.ndarray) -> Face:
    surface = BRepAdaptor_Surface(face, True)
    kind = SURFACE_KINDS.get(surface.GetType(), "other")
    area = GProp_GProps()
    BRepGProp.SurfaceProperties_s(face, area)
    edges = set()
    explorer = TopExp_Explorer(face, TopAbs_EDGE)
    while explorer.More():
        edges.add(edge_map.FindIndex(explorer.Current()))
        explorer.Next()
    result = Face(index, kind, area.Mass() * MM_TO_M ** 2, frozenset(edges), nodes_m=nodes_mm * MM_TO_M)
    umin, umax, vmin, vmax = BRepTools.UVBounds_s(face)
    result.u_span_rad = umax - umin
    point_mm, normal = _point_and_normal(face, 0.5 * (umin + umax), 0.5 * (vmin + vmax))
    if kind == "plane":
        result.normal = normal
        result.point = _vec(area.CentreOfMass()) * MM_TO_M
    elif kind == "cylinder":
        cylinder = surface.Cylinder()
        axis = cylinder.Axis()
        result.axis_point = _vec(axis.Location()) * MM_TO_M
        result.axis_direction = _vec(axis.Direction())
        result.radius_m = cylinder.Radius() * MM_TO_M
        result.convex = _points_away(point_mm, normal, _vec(axis.Location()), result.axis_direction)
    elif kind == "cone":
        cone = surface.Cone()
        result.axis_point = _vec(cone.Apex()) * MM_TO_M
        result.axis_direction = _vec(cone.Axis().Direction())
        result.semi_angle_rad = cone.SemiAngle()
        result.radius_m = cone.RefRadius() * MM_TO_M
    elif kind == "sphere":
        sphere = surface.Sphere()
        result.center = _vec(sphere.Location()) * MM_TO_M
        result.radius_m = sphere.Radius() * MM_TO_M
        radial = point_mm - _vec(sphere.Location())
        result.convex = bool(radial @ normal > 0)
    elif kind == "torus":
        torus = surface.Torus()
        result.center = _vec(torus.Location()) * MM_TO_M
        result.axis_direction = _vec(torus.Axis().Direction())
        result.radius_m = torus.MajorRadius() * MM_TO_M
        result.minor_radius_m = torus.MinorRadius() * MM_TO_M
    return result


def _point_and_normal(face, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    """A surface point [mm] and the face's outward unit normal there (the face orientation applied)."""
    point, normal = gp_Pnt(), gp_Vec()
    BRepGProp_Face(face).Normal(u, v, point, normal)
    vector = _vec(normal)
    return _vec(point), vector / np.linalg.norm(vector)


def _points_away(point: np.ndarray, normal: np.ndarray, axis_point: np.ndarray, axis_direction: np.ndarray) -> bool:
    """True if the normal at ``point`` points away from the axis (material inside: a pin)."""
    offset = point - axis_point
    radial = offset - (offset @ axis_direction) * axis_direction
    return bool(radial @ normal > 0)


def _features(faces: list[Face], part: str, lead_in_m: float) -> list[BrepFeature]:
    planes = _group(faces, "plane", _same_plane)
    cylinders = _group(faces, "cylinder", _same_cylinder)
    spheres = _group(faces, "sphere", _same_sphere)
    features: list[BrepFeature] = []
    plane_of_face: dict[int, BrepFeature] = {}
    for count, group in enumerate(planes, start=1):
        area = sum(f.area_m2 for f in group)
        point = sum((f.plane()[0] * f.area_m2 for f in group), np.zeros(3)) / area
        normal = group[0].plane()[1]
        nodes = np.concatenate([f.nodes_m for f in group]) if any(len(f.nodes_m) for f in group) else point[None]
        in_plane = (nodes - point) - np.outer((nodes - point) @ normal, normal)
        extent = float(np.max(np.linalg.norm(in_plane, axis=1)))
        feature = BrepFeature(f"{part}_plane{count}", part, "plane", "face", point, normal, None,
                              extent if extent > 0 else None, tuple(f.index for f in group), area)
        features.append(feature)
        for face in group:
            plane_of_face[face.index] = feature
    counts = {"hole": 0, "pin": 0}
    for group in cylinders:
        if sum(f.u_span_rad for f in group) < MIN_AXIS_COVERAGE_RAD:
            continue
        first = group[0]
        axis_point, axis_direction = first.axis()
        direction = canonical_direction(axis_direction)
        nodes = np.concatenate([f.nodes_m for f in group])
        t = (nodes - axis_point) @ direction
        t0, t1 = float(t.min()), float(t.max())
        axis_middle = axis_point + 0.5 * (t0 + t1) * direction
        role = "pin" if first.convex else "hole"
        counts[role] += 1
        half = 0.5 * (t1 - t0)
        feature = BrepFeature(f"{part}_{role}{counts[role]}", part, "axis", role, axis_middle, direction, first.radius_m,
                              half + lead_in_m if role == "hole" else None, tuple(f.index for f in group),
                              sum(f.area_m2 for f in group), (-half, half))
        edges = set().union(*(f.edges for f in group))
        for face in faces:
            plane = plane_of_face.get(face.index)
            if plane is None or not (face.edges & edges) or abs(abs(plane.direction @ direction) - 1.0) > 1e-9:
                continue
            position = float((plane.point - axis_middle) @ direction)
            feature.ends[plane.name] = 1 if position < 0 else -1
        features.append(feature)
    counts = {"ball": 0, "socket": 0}
    for group in spheres:
        first = group[0]
        role = "ball" if first.convex else "socket"
        counts[role] += 1
        features.append(BrepFeature(f"{part}_{role}{counts[role]}", part, "point", role, first.sphere()[0], None,
                                    first.radius_m, None, tuple(f.index for f in group),
                                    sum(f.area_m2 for f in group)))
    return features


def _group(faces: list[Face], kind: str, same) -> list[list[Face]]:
    groups: list[list[Face]] = []
    for face in faces:
        if face.kind != kind:
            continue
        for group in groups:
            if same(group[0], face):
                group.append(face)
                break
        else:
            groups.append([face])
    return groups


def _same_plane(a: Face, b: Face) -> bool:
    (a_point, a_normal), (b_point, b_normal) = a.plane(), b.plane()
    return bool(a_normal @ b_normal > 1.0 - SAME_ANGLE_RAD
                and abs((b_point - a_point) @ a_normal) < SAME_DISTANCE_MM * MM_TO_M)


def _on_line(a_point, a_direction, b_point) -> bool:
    offset = b_point - a_point
    return float(np.linalg.norm(offset - (offset @ a_direction) * a_direction)) < SAME_DISTANCE_MM * MM_TO_M


def _same_cylinder(a: Face, b: Face) -> bool:
    (a_point, a_direction), (b_point, b_direction) = a.axis(), b.axis()
    return bool(abs(abs(a_direction @ b_direction) - 1.0) < SAME_ANGLE_RAD
                and _on_line(a_point, a_direction, b_point)
                and abs(a.radius() - b.radius()) < SAME_DISTANCE_MM * MM_TO_M and a.convex == b.convex)


def _same_sphere(a: Face, b: Face) -> bool:
    (a_center, a_radius), (b_center, b_radius) = a.sphere(), b.sphere()
    return bool(np.linalg.norm(a_center - b_center) < SAME_DISTANCE_MM * MM_TO_M
                and abs(a_radius - b_radius) < SAME_DISTANCE_MM * MM_TO_M and a.convex == b.convex)
