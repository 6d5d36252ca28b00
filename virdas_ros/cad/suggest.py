"""Suggested assembly relations between B-rep features of different parts, judged at the parts' placements.

Rules (docs/scene-format.md, "Parts from STEP"):
- insert: a hole and a pin with parallel axes whose radii fit (0 <= hole - pin <= ``fit``);
  two holes of equal radius on one line (aligned bores).
- mate with an insert: a plane bounding the hole and a plane bounding the pin, perpendicular to
  the axis, with opposed normals, from which hole and pin run the same way (the pin's end on a
  blind hole's bottom; a shoulder on the hole's mouth), the pin not longer than a blind hole.
- mate of touching faces: opposed coplanar planes whose extents overlap (parts in contact).
- coincident (a spherical joint): a ball in a socket of fitting radius.
Everything is numpy on BrepFeature objects; no Open CASCADE here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from virdas_ros.cad.brep import BrepFeature
from virdas_ros.core.errors import CadError


@dataclass(frozen=True)
class SuggestSettings:
    """``fit_rel``: largest radial clearance as a fraction of the smaller radius (hole - pin, socket - ball);
    ``angle_rad``/``distance_m``: how exactly axes must be parallel and faces coplanar at the placements."""

    fit_rel: float = 0.1
    angle_rad: float = 1e-6
    distance_m: float = 1e-6


@dataclass(frozen=True)
class WorldFeature:
    """A feature with its geometry in the world frame [m]."""

    feature: BrepFeature
    point: np.ndarray
    direction: np.ndarray | None

    @property
    def unit(self) -> np.ndarray:
        """``direction`` of an axis or a plane; CadError for a point feature, which has none."""
        if self.direction is None:
            raise CadError(f"feature {self.feature.name!r} is a point: it has no direction")
        return self.direction


def to_world(feature: BrepFeature, part2world: np.ndarray) -> WorldFeature:
    point = part2world[:3, :3] @ feature.point + part2world[:3, 3]
    direction = None if feature.direction is None else part2world[:3, :3] @ feature.direction
    return WorldFeature(feature, point, direction)


def suggest_relations(features: dict[str, list[BrepFeature]], part2world: dict[str, np.ndarray],
                      settings: SuggestSettings = SuggestSettings()) -> dict[str, dict]:
    """Constraints (assembly-schema mappings, by name) suggested between the parts' features.

    ``features``: part name -> its features (part frame); ``part2world``: part name -> (4, 4) [m].
    The parent (feature ``a``) of an insert or mate is the hole's part; of a coincidence, the socket's.
    """
    world = {part: [to_world(f, part2world[part]) for f in items] for part, items in features.items()}
    by_name = {w.feature.name: w for items in world.values() for w in items}
    parts = sorted(world)
    constraints: dict[str, dict] = {}
    mated: set[frozenset[str]] = set()
    for i, first in enumerate(parts):
        for second in parts[i + 1:]:
            pair = world[first] + world[second]
            for a, b in _inserts(world[first], world[second], settings):
                constraints[f"insert__{a.feature.name}__{b.feature.name}"] = {"type": "insert", "a": a.feature.name,
                                                                              "b": b.feature.name}
                for plane_a, plane_b in _insert_mates(a, b, by_name, settings):
                    key = frozenset((plane_a, plane_b))
                    if key not in mated:
                        mated.add(key)
                        constraints[f"mate__{plane_a}__{plane_b}"] = {"type": "mate", "a": plane_a, "b": plane_b}
            for a, b in _touching(world[first], world[second], settings):
                key = frozenset((a.feature.name, b.feature.name))
                if key not in mated:
                    mated.add(key)
                    constraints[f"mate__{a.feature.name}__{b.feature.name}"] = {"type": "mate", "a": a.feature.name,
                                                                                "b": b.feature.name}
            for a, b in _sockets(pair, settings):
                constraints[f"spherical__{a.feature.name}__{b.feature.name}"] = {"type": "coincident",
                                                                                "a": a.feature.name, "b": b.feature.name}
    return constraints


def _fits(outer: float, inner: float, settings: SuggestSettings) -> bool:
    clearance = outer - inner
    return -settings.distance_m <= clearance <= settings.fit_rel * inner + settings.distance_m


def _parallel(a: np.ndarray, b: np.ndarray, settings: SuggestSettings) -> bool:
    return abs(float(a @ b)) >= np.cos(settings.angle_rad) - 1e-15


def _line_distance(a: WorldFeature, b: WorldFeature) -> float:
    offset = b.point - a.point
    return float(np.linalg.norm(offset - (offset @ a.unit) * a.unit))


def _inserts(first: list[WorldFeature], second: list[WorldFeature], settings: SuggestSettings):
    axes = [(a, b) for a in first for b in second if a.feature.kind == "axis" and b.feature.kind == "axis"]
    for a, b in axes:
        if not _parallel(a.unit, b.unit, settings):
            continue
        roles = {a.feature.role, b.feature.role}
        if roles == {"hole", "pin"}:
            hole, pin = (a, b) if a.feature.role == "hole" else (b, a)
            if _fits(hole.feature.radius, pin.feature.radius, settings):
                yield hole, pin
        elif roles == {"hole"}:
            if (abs(a.feature.radius - b.feature.radius) <= settings.distance_m
                    and _line_distance(a, b) <= settings.distance_m):
                yield a, b


def _insert_mates(a: WorldFeature, b: WorldFeature, by_name: dict[str, WorldFeature], settings: SuggestSettings):
    """Plane pairs bounding the two cylinders of an insert that seat them (see the module docstring)."""
    both_holes = a.feature.role == b.feature.role == "hole"
    for plane_a, sign_a in a.feature.ends.items():
        for plane_b, sign_b in b.feature.ends.items():
            pa, pb = by_name[plane_a], by_name[plane_b]
            if float(pa.unit @ pb.unit) > -np.cos(settings.angle_rad):
                continue  # not opposed
            run_a = sign_a * a.unit
            run_b = sign_b * b.unit
            same_way = float(run_a @ run_b) > 0
            if both_holes:
                if same_way:
                    continue  # stacked plates: their bores run away from the common face on either side
            else:
                if not same_way:
                    continue  # the pin would stand on the hole's rim, outside it
                if _closed_far_end(a.feature, plane_a, by_name) and _length(b.feature) > _length(a.feature) + settings.distance_m:
                    continue  # the pin is longer than the blind hole is deep
            yield plane_a, plane_b


def _length(feature: BrepFeature) -> float:
    return feature.extent[1] - feature.extent[0]


def _closed_far_end(hole: BrepFeature, near_plane: str, by_name: dict[str, WorldFeature]) -> bool:
    """True if the end of ``hole`` opposite ``near_plane`` is closed by a bottom face."""
    run = hole.ends[near_plane]
    for name, sign in hole.ends.items():
        if name == near_plane or sign == run:
            continue
        # A bottom's outward normal points back into the bore; a mouth's points out of it.
        bottom_normal = by_name[name].feature.unit
        if float(bottom_normal @ (run * hole.unit)) < 0:
            return True
    return False


def _touching(first: list[WorldFeature], second: list[WorldFeature], settings: SuggestSettings):
    for a in first:
        if a.feature.kind != "plane":
            continue
        for b in second:
            if b.feature.kind != "plane" or float(a.unit @ b.unit) > -np.cos(settings.angle_rad):
                continue
            gap = float((b.point - a.point) @ a.unit)
            if abs(gap) > settings.distance_m:
                continue
            offset = b.point - a.point
            in_plane = float(np.linalg.norm(offset - (offset @ a.unit) * a.unit))
            if in_plane < (a.feature.capture_radius_m or 0.0) + (b.feature.capture_radius_m or 0.0):
                yield a, b


def _sockets(pair: list[WorldFeature], settings: SuggestSettings):
    sockets = [w for w in pair if w.feature.role == "socket"]
    balls = [w for w in pair if w.feature.role == "ball"]
    for socket in sockets:
        for ball in balls:
            if socket.feature.part != ball.feature.part and _fits(socket.feature.radius, ball.feature.radius, settings):
                yield socket, ball
