"""Per-pair friction and restitution through per-body values: Bullet combines two bodies' values by product.

PyBullet has no per-pair surface values and no contact-modification callback: a contact's
friction is ``friction_a * friction_b`` (clamped to ``MAX_COMBINED_FRICTION``) and its restitution
``restitution_a * restitution_b``, both taken when the narrowphase adds the contact point, every
step. A pair's own value is therefore reached by choosing the bodies' values for the pairs that
are near each other at the time: in log space each near pair is one linear equation
``log x_a + log x_b = log target``, solved by least squares over the connected groups of near
pairs that hold an overridden pair. Trees and odd cycles of contacts (two parts on the ground
touching each other) are solved exactly; an even cycle with contradicting targets cannot be,
and the applied values (what Bullet uses, reported in the contact records) then differ from the
requested ones. Groups without an override keep the parts' own values exactly.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

# Bullet clamps a contact's combined friction to this (btManifoldResult, MAX_FRICTION).
MAX_COMBINED_FRICTION = 10.0
# Zero has no logarithm: a frictionless or inelastic value is applied as this (no measurable effect).
VALUE_FLOOR = 1e-6
# Weight pulling each body towards its own value: fixes the values an equation set leaves free.
_PRIOR_WEIGHT = 1e-12

Pair = tuple[int, int]


def solve_values(own: np.ndarray, near: Iterable[Pair], targets: Mapping[Pair, float]) -> np.ndarray:
    """Per-body values (n,) such that ``value[a] * value[b]`` is ``targets[(a, b)]`` for the overridden
    near pairs and the product of the own values for the other near pairs, as closely as a product
    rule allows (least squares in log space). ``near``: index pairs (a < b); ``targets``: overridden pairs."""
    own = np.asarray(own, dtype=float)
    values = own.copy()
    edges = sorted({(min(a, b), max(a, b)) for a, b in near if a != b})
    if not edges or not targets:
        return values
    # connected groups of the near graph; only those holding an override are solved
    parent = list(range(len(own)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in edges:
        parent[root(a)] = root(b)
    wanted_roots = {root(a) for a, b in edges if (a, b) in targets}
    for group_root in wanted_roots:
        group_edges = [(a, b) for a, b in edges if root(a) == group_root]
        members = sorted({i for edge in group_edges for i in edge})
        column = {body: k for k, body in enumerate(members)}
        floor_own = np.log(np.maximum(own[members], VALUE_FLOOR))
        rows = np.zeros((len(group_edges) + len(members), len(members)))
        rhs = np.zeros(len(group_edges) + len(members))
        for r, (a, b) in enumerate(group_edges):
            rows[r, column[a]] = rows[r, column[b]] = 1.0
            target = targets.get((a, b))
            rhs[r] = (np.log(max(target, VALUE_FLOOR)) if target is not None
                      else floor_own[column[a]] + floor_own[column[b]])
        prior = np.sqrt(_PRIOR_WEIGHT)
        rows[len(group_edges):] = prior * np.eye(len(members))
        rhs[len(group_edges):] = prior * floor_own
        logs, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
        values[members] = np.exp(logs)
    return values


def friction_target(model: int, coefficient: float) -> float:
    """The combined coefficient Bullet must apply for a friction model (0 none, 1 infinite, 2 Coulomb)."""
    if model == 0:
        return 0.0
    if model == 1:
        return MAX_COMBINED_FRICTION
    return float(coefficient)


def applied_friction(value_a: float, value_b: float) -> float:
    """The friction coefficient Bullet applies between two bodies' values."""
    return float(min(value_a * value_b, MAX_COMBINED_FRICTION))


__all__ = ("MAX_COMBINED_FRICTION", "VALUE_FLOOR", "applied_friction", "friction_target", "solve_values")
