"""Where a part can go, and whether two parts can ever touch: swept convex hulls and one small LP.

A part's *reach* is a convex set that holds every pose its joints allow: the convex hull of
points (n, 3) [m] swept along a direction over a range of offsets (a prismatic joint: the hull
moved along the axis; a fixed part: no sweep), or a cube around a centre (a revolute or
spherical joint: every point stays within a distance of a point on the axis). Two reaches that
are farther apart than a margin can never bring their parts into contact, whatever the joints'
motion, so the pair need not be collision-checked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog


@dataclass(frozen=True)
class Reach:
    """conv(points) + s * direction for s in [low, high] (no sweep: direction None); frame: the scene's [m]."""

    points_m: np.ndarray
    direction: np.ndarray | None = None
    low_m: float = 0.0
    high_m: float = 0.0

    @staticmethod
    def ball(center_m, radius_m: float) -> Reach:
        """A cube holding the ball (a linear program needs polytopes; the cube is the conservative one)."""
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return Reach(np.asarray(center_m, float) + radius_m * corners)

    def bounding_sphere(self) -> tuple[np.ndarray, float, np.ndarray | None, float, float]:
        center = self.points_m.mean(axis=0)
        radius = float(np.max(np.linalg.norm(self.points_m - center, axis=1)))
        return center, radius, self.direction, self.low_m, self.high_m


def _segment_distance(p, d, lo, hi, q, e, lo2, hi2) -> float:
    """A lower bound on the distance between two swept points (segments or lines, or points when d is None)."""
    d = np.zeros(3) if d is None else d
    e = np.zeros(3) if e is None else e
    # minimise |p + s d - q - t e| over the box s in [lo, hi], t in [lo2, hi2] (a small convex QP):
    # the unconstrained lines first, then the box edges
    def distance(s, t):
        return float(np.linalg.norm(p + s * d - q - t * e))
    candidates = []
    a, b, c = d @ d, d @ e, e @ e
    w = p - q
    denominator = a * c - b * b
    if denominator > 1e-12:
        s = (b * (e @ w) - c * (d @ w)) / denominator
        t = (a * (e @ w) - b * (d @ w)) / denominator
        if lo <= s <= hi and lo2 <= t <= hi2:
            candidates.append(distance(s, t))
    finite = [v for v in (lo, hi) if np.isfinite(v)]
    finite2 = [v for v in (lo2, hi2) if np.isfinite(v)]
    for s in finite:  # fix s, best t
        t = float(np.clip(((p + s * d - q) @ e) / c, lo2, hi2)) if c > 0 else 0.0
        candidates.append(distance(s, t))
    for t in finite2:
        s = float(np.clip(((q + t * e - p) @ d) / a, lo, hi)) if a > 0 else 0.0
        candidates.append(distance(s, t))
    if a > 0 and c > 0 and denominator <= 1e-12:  # parallel lines: the distance between them
        offset = w - (w @ d) / a * d
        candidates.append(float(np.linalg.norm(offset)) if not (finite or finite2) else min(candidates, default=np.inf))
    if not candidates:
        return float(np.linalg.norm(w)) if a == 0 and c == 0 else 0.0
    return min(candidates)


def can_touch(a: Reach, b: Reach, margin_m: float) -> bool:
    """Whether some pose in ``a`` comes within ``margin_m`` of some pose in ``b`` (conservative: True when unsure)."""
    ca, ra, da, la, ha = a.bounding_sphere()
    cb, rb, db, lb, hb = b.bounding_sphere()
    if _segment_distance(ca, da, la, ha, cb, db, lb, hb) > ra + rb + margin_m:
        return False
    # Feasibility LP: sum(l_i a_i) + s da + g = sum(m_j b_j) + t db, l and m convex weights,
    # |g| <= margin per axis (the margin as a box: a superset of the ball, so still conservative).
    na, nb = len(a.points_m), len(b.points_m)
    n = na + nb + 2 + 3
    equality = np.zeros((5, n))
    equality[:3, :na] = a.points_m.T
    equality[:3, na:na + nb] = -b.points_m.T
    equality[:3, na + nb] = np.zeros(3) if da is None else da
    equality[:3, na + nb + 1] = np.zeros(3) if db is None else -db
    equality[:3, na + nb + 2:] = np.eye(3)
    equality[3, :na] = 1.0
    equality[4, na:na + nb] = 1.0
    rhs = np.array([0.0, 0.0, 0.0, 1.0, 1.0])
    bounds = ([(0.0, None)] * (na + nb)
              + [(None if not np.isfinite(la) else la, None if not np.isfinite(ha) else ha) if da is not None else (0.0, 0.0)]
              + [(None if not np.isfinite(lb) else lb, None if not np.isfinite(hb) else hb) if db is not None else (0.0, 0.0)]
              + [(-margin_m, margin_m)] * 3)
    result = linprog(np.zeros(n), A_eq=equality, b_eq=rhs, bounds=bounds, method="highs")
    if result.status == 2:  # infeasible: no pose of one reaches the other
        return False
    return True


__all__ = ("Reach", "can_touch")
