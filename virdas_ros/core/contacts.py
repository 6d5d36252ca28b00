"""Contact classification against triangle meshes (vertex/face or edge/edge) and stable contact ids.

Pure numpy. A mesh is described by ``MeshFeatures``: its geometric corners (vertices on at
least one sharp edge), its sharp edges (dihedral angle above a threshold, or boundary edges),
and its triangles with outward unit normals, all in the part frame [m]. ``classify_contact``
takes one contact point pair from the collision detector (scene frame) and decides, as in the
paper (section 1.2), whether a vertex of one part touches a face of the other (the vertex's
owner is the master, the normal is the face's outward normal) or two edges cross (normal
``e_m x e_s``, oriented from the slave towards the master).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from virdas_ros.core.errors import InputError

TYPE_VERTEX_FACE = 0
TYPE_EDGE_EDGE = 1
FRICTION_NONE, FRICTION_INFINITE, FRICTION_COULOMB = 0, 1, 2
# Dihedral angle above which an edge between two triangles is a geometric edge [rad].
SHARP_EDGE_ANGLE_RAD = np.deg2rad(10.0)
# Edges closer than this to parallel are not "crossing" (sine of the angle).
PARALLEL_SINE = 0.05


@dataclass(frozen=True)
class MeshFeatures:
    """Corners (V, 3), sharp edges as endpoint pairs (E, 2, 3), triangles (F, 3, 3) and their
    outward unit normals (F, 3), all in the part frame [m]; ``corner_ids``/``edge_ids`` index
    the source mesh's vertices/unique edges so that contact keys stay stable."""

    corners: np.ndarray
    corner_ids: np.ndarray
    edges: np.ndarray
    edge_ids: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    # What every classification would recompute from the above: each edge's direction and squared length,
    # each triangle's edge vectors from its first corner, their dot products and its size.
    edge_directions: np.ndarray = field(init=False, repr=False, compare=False)
    edge_length2: np.ndarray = field(init=False, repr=False, compare=False)
    triangle_v0: np.ndarray = field(init=False, repr=False, compare=False)
    triangle_v1: np.ndarray = field(init=False, repr=False, compare=False)
    triangle_dots: tuple = field(init=False, repr=False, compare=False)  # d00, d01, d11, denominator, size

    def __post_init__(self) -> None:
        start, end = self.edges[:, 0], self.edges[:, 1]
        direction = end - start
        object.__setattr__(self, "edge_directions", direction)
        object.__setattr__(self, "edge_length2", np.maximum(np.einsum("ij,ij->i", direction, direction), 1e-30))
        a, b, c = self.triangles[:, 0], self.triangles[:, 1], self.triangles[:, 2]
        v0, v1 = b - a, c - a
        d00 = np.einsum("ij,ij->i", v0, v0)
        d01 = np.einsum("ij,ij->i", v0, v1)
        d11 = np.einsum("ij,ij->i", v1, v1)
        object.__setattr__(self, "triangle_v0", v0)
        object.__setattr__(self, "triangle_v1", v1)
        object.__setattr__(self, "triangle_dots", (d00, d01, d11, np.maximum(d00 * d11 - d01 * d01, 1e-30),
                                                   np.sqrt(np.maximum(np.maximum(d00, d11), 1e-30))))

    @staticmethod
    def from_mesh(vertices: np.ndarray, faces: np.ndarray, sharp_angle_rad: float = SHARP_EDGE_ANGLE_RAD) -> MeshFeatures:
        """Features of a triangle mesh: ``vertices`` (V, 3) [m], ``faces`` (F, 3) indices, outward winding."""
        vertices = np.asarray(vertices, dtype=float)
        faces = np.asarray(faces, dtype=int)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise InputError(f"mesh: expected vertices (V, 3) and faces (F, 3), got {vertices.shape} and {faces.shape}")
        triangles = vertices[faces]
        normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        lengths = np.linalg.norm(normals, axis=1)
        keep = lengths > 1e-18
        faces, triangles, normals = faces[keep], triangles[keep], normals[keep] / lengths[keep, None]
        # unique edges with the faces on each side
        edge_pairs = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        owner = np.tile(np.arange(len(faces)), 3)
        unique, inverse = np.unique(edge_pairs, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        sharp = np.zeros(len(unique), bool)
        first_face = np.full(len(unique), -1)
        count = np.zeros(len(unique), int)
        for edge, face in zip(inverse, owner):
            if first_face[edge] < 0:
                first_face[edge] = face
            else:
                cosine = float(normals[first_face[edge]] @ normals[face])
                if cosine < np.cos(sharp_angle_rad):
                    sharp[edge] = True
            count[edge] += 1
        sharp |= count != 2  # boundary or non-manifold edges
        edge_ids = np.flatnonzero(sharp)
        corner_ids = np.unique(unique[sharp].reshape(-1))
        return MeshFeatures(vertices[corner_ids], corner_ids, vertices[unique[sharp]], edge_ids, triangles, normals)

    @staticmethod
    def plane(height_m: float = 0.0, half_size_m: float = 1e3) -> MeshFeatures:
        """A horizontal ground square z = ``height_m`` facing +z, with no corners or edges in reach."""
        s = half_size_m
        vertices = np.array([[-s, -s, height_m], [s, -s, height_m], [s, s, height_m], [-s, s, height_m]])
        triangles = vertices[np.array([[0, 1, 2], [0, 2, 3]])]
        normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
        return MeshFeatures(np.zeros((0, 3)), np.zeros(0, int), np.zeros((0, 2, 3)), np.zeros(0, int), triangles, normals)


@dataclass(frozen=True)
class ContactClass:
    """A classified contact; vectors in the scene frame. ``master`` is "a" or "b".

    ``master_feature``/``slave_feature``: corner or edge ids (slave -1 for a face), used as keys.
    ``exact``: False when the point is at no corner and no crossing (a face/face or edge/face
    patch point, reported as vertex/face with the detector's normal).
    """

    type: int
    master: str
    position_m: np.ndarray
    edge_master: np.ndarray
    edge_slave: np.ndarray
    normal: np.ndarray
    master_feature: int
    slave_feature: int
    exact: bool


def _transform(points: np.ndarray, a2b: np.ndarray) -> np.ndarray:
    return points @ a2b[:3, :3].T + a2b[:3, 3]


def _nearest_corner(features: MeshFeatures, point: np.ndarray) -> tuple[int, float]:
    if len(features.corners) == 0:
        return -1, np.inf
    distances = np.linalg.norm(features.corners - point, axis=1)
    index = int(np.argmin(distances))
    return index, float(distances[index])


def _segment_distances(features: MeshFeatures, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    start, direction = features.edges[:, 0], features.edge_directions
    t = np.clip(np.einsum("ij,ij->i", point - start, direction) / features.edge_length2, 0.0, 1.0)
    closest = start + t[:, None] * direction
    return np.linalg.norm(closest - point, axis=1), t


def _nearest_edge(features: MeshFeatures, point: np.ndarray) -> tuple[int, float]:
    if len(features.edges) == 0:
        return -1, np.inf
    distances, _ = _segment_distances(features, point)
    index = int(np.argmin(distances))
    return index, float(distances[index])


def _face_normal_at(features: MeshFeatures, point: np.ndarray, tolerance_m: float) -> np.ndarray | None:
    """Outward normal (part frame) of the triangle nearest to ``point`` within ``tolerance_m``."""
    a = features.triangles[:, 0]
    plane_distance = np.einsum("ij,ij->i", point - a, features.normals)
    projected = point - plane_distance[:, None] * features.normals
    # barycentric inside test with a tolerance proportional to the triangle size
    v0, v1, v2 = features.triangle_v0, features.triangle_v1, projected - a
    d00, d01, d11, denominator, size = features.triangle_dots
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    v = (d11 * d20 - d01 * d21) / denominator
    w = (d00 * d21 - d01 * d20) / denominator
    u = 1.0 - v - w
    slack = tolerance_m / size
    inside = (u >= -slack) & (v >= -slack) & (w >= -slack)
    candidates = np.flatnonzero(inside & (np.abs(plane_distance) <= tolerance_m))
    if candidates.size == 0:
        return None
    best = candidates[np.argmin(np.abs(plane_distance[candidates]))]
    return features.normals[best]


def _unit(vector: np.ndarray) -> np.ndarray:
    norm = math.sqrt(float(vector @ vector))  # np.linalg.norm's own formula for a vector, without its overhead
    return vector / norm if norm > 1e-15 else np.zeros(3)


def _check_vector(value, what: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    # three scalar tests: a numpy reduction costs more than the rest of the check
    if array.shape != (3,) or not all(math.isfinite(x) for x in array.tolist()):
        raise InputError(f"{what}: expected 3 finite numbers, got {np.asarray(value).tolist()!r}")
    return array


def classify_contact(point_on_a_world_m, point_on_b_world_m, normal_on_b_world, features_a: MeshFeatures,
                     a2world: np.ndarray, features_b: MeshFeatures, b2world: np.ndarray,
                     tolerance_m: float, world2a: np.ndarray | None = None,
                     world2b: np.ndarray | None = None) -> ContactClass:
    """Classify one contact between meshes A and B (module docstring).

    Args:
        point_on_a_world_m, point_on_b_world_m: (3,) [m] the detector's closest points on A and B.
        normal_on_b_world: (3,) unit, the detector's normal, from B towards A.
        a2world, b2world: (4, 4) part frames in the scene frame.
        tolerance_m: distance [m] within which a point is "at" a corner or on an edge or a face.
        world2a, world2b: ``np.linalg.inv`` of a2world and b2world, when the caller has them already
            (several contacts of the same parts).
    """
    point_a = _check_vector(point_on_a_world_m, "contact point on A")
    point_b = _check_vector(point_on_b_world_m, "contact point on B")
    normal_b = _unit(_check_vector(normal_on_b_world, "contact normal"))
    world2a = np.linalg.inv(a2world) if world2a is None else world2a
    world2b = np.linalg.inv(b2world) if world2b is None else world2b
    local_a = _transform(point_a[None], world2a)[0]
    local_b = _transform(point_b[None], world2b)[0]
    corner_a, distance_a = _nearest_corner(features_a, local_a)
    corner_b, distance_b = _nearest_corner(features_b, local_b)
    zero = np.zeros(3)
    if distance_a <= tolerance_m or distance_b <= tolerance_m:
        a_is_master = distance_a <= distance_b
        master_features, master2world, corner = (
            (features_a, a2world, corner_a) if a_is_master else (features_b, b2world, corner_b))
        slave_features, slave2world = (features_b, b2world) if a_is_master else (features_a, a2world)
        vertex_world = _transform(master_features.corners[corner][None], master2world)[0]
        vertex_in_slave = _transform(vertex_world[None], world2b if a_is_master else world2a)[0]
        face_normal = _face_normal_at(slave_features, vertex_in_slave, tolerance_m)
        fallback = normal_b if a_is_master else -normal_b
        normal = slave2world[:3, :3] @ face_normal if face_normal is not None else fallback
        return ContactClass(TYPE_VERTEX_FACE, "a" if a_is_master else "b", vertex_world, zero, zero, normal,
                            int(master_features.corner_ids[corner]), -1, True)
    edge_a, edge_distance_a = _nearest_edge(features_a, local_a)
    # B's nearest edge matters only when A's point is on an edge (the meshes' edges are the costly test)
    edge_b, edge_distance_b = _nearest_edge(features_b, local_b) if edge_distance_a <= tolerance_m else (-1, np.inf)
    if edge_distance_a <= tolerance_m and edge_distance_b <= tolerance_m:
        segment_a = _transform(features_a.edges[edge_a], a2world)
        segment_b = _transform(features_b.edges[edge_b], b2world)
        e_m = _unit(segment_a[1] - segment_a[0])
        e_s = _unit(segment_b[1] - segment_b[0])
        cross = np.array([e_m[1] * e_s[2] - e_m[2] * e_s[1], e_m[2] * e_s[0] - e_m[0] * e_s[2],
                          e_m[0] * e_s[1] - e_m[1] * e_s[0]])  # np.cross's products, without its overhead
        if math.sqrt(float(cross @ cross)) > PARALLEL_SINE:
            if cross @ normal_b < 0:  # orient n = e_m x e_s from the slave (B) towards the master (A)
                e_s = -e_s
                cross = -cross
            # crossing point: midpoint of the closest points of the two edge lines
            w0 = segment_a[0] - segment_b[0]
            b_dot = e_m @ e_s
            denominator = 1.0 - b_dot * b_dot
            s = (b_dot * (e_s @ w0) - (e_m @ w0)) / denominator
            t = ((e_s @ w0) - b_dot * (e_m @ w0)) / denominator
            crossing = 0.5 * ((segment_a[0] + s * e_m) + (segment_b[0] + t * e_s))
            return ContactClass(TYPE_EDGE_EDGE, "a", crossing, e_m, e_s, _unit(cross),
                                int(features_a.edge_ids[edge_a]), int(features_b.edge_ids[edge_b]), True)
    return ContactClass(TYPE_VERTEX_FACE, "a", 0.5 * (point_a + point_b), zero, zero, normal_b,
                        int(features_a.corner_ids[corner_a]) if corner_a >= 0 else -1, -1, False)


@dataclass
class ContactTracker:
    """Stable ids for contacts keyed by (master, slave, type, features); ids are never reused."""

    next_id: int = 1
    ids: dict[tuple, int] = field(default_factory=dict)

    def update(self, keys: Iterable[tuple]) -> tuple[list[int], set[int], set[int]]:
        """Ids for ``keys`` (in order), and the sets of ids added and removed since the last update."""
        keys = list(keys)
        previous = dict(self.ids)
        current: dict[tuple, int] = {}
        ids = []
        for key in keys:
            if key not in current:
                if key in previous:
                    current[key] = previous[key]
                else:
                    current[key] = self.next_id
                    self.next_id += 1
            ids.append(current[key])
        self.ids = current
        added = set(current.values()) - set(previous.values())
        removed = set(previous.values()) - set(current.values())
        return ids, added, removed


def combine_friction(model_a: int, mu_a: float, model_b: int, mu_b: float) -> tuple[int, float]:
    """The friction model and coefficient of a contact between two parts' surface settings.

    Infinite on either side wins, then none on either side, else Coulomb with the product of
    the coefficients (PyBullet's combination rule).
    """
    if FRICTION_INFINITE in (model_a, model_b):
        return FRICTION_INFINITE, float("inf")
    if FRICTION_NONE in (model_a, model_b):
        return FRICTION_NONE, 0.0
    return FRICTION_COULOMB, float(mu_a * mu_b)
