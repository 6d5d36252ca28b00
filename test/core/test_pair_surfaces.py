"""Per-pair values through per-body values under Bullet's product rule (core.pair_surfaces)."""

from __future__ import annotations

import numpy as np

from virdas_ros.core.pair_surfaces import MAX_COMBINED_FRICTION, VALUE_FLOOR, applied_friction, friction_target, solve_values


def test_groups_without_an_override_keep_the_own_values_exactly():
    own = np.array([0.3, 0.5, 0.0, 0.8])
    values = solve_values(own, [(0, 1), (2, 3)], {(0, 1): 0.1})
    assert np.array_equal(values[2:], own[2:])
    assert np.isclose(values[0] * values[1], 0.1)
    assert np.array_equal(solve_values(own, [(0, 1)], {}), own)


def test_a_tree_of_contacts_is_met_exactly():
    # ground 3 under parts 0, 1, 2; part 0 on part 1 overridden
    own = np.array([0.4, 0.6, 0.5, 0.8])
    near = [(0, 3), (1, 3), (2, 3), (0, 1)]  # a triangle 0-1-3 (odd cycle) plus a leaf
    values = solve_values(own, near, {(0, 1): 0.05})
    assert np.isclose(values[0] * values[1], 0.05, rtol=1e-9)
    for a, b in [(0, 3), (1, 3), (2, 3)]:
        assert np.isclose(values[a] * values[b], own[a] * own[b], rtol=1e-9)


def test_an_even_cycle_with_contradicting_targets_is_a_compromise():
    own = np.array([0.5, 0.5, 0.5, 0.5])
    near = [(0, 1), (1, 2), (2, 3), (0, 3)]
    values = solve_values(own, near, {(0, 1): 0.01})
    products = [values[a] * values[b] for a, b in near]
    assert not np.isclose(products[0], 0.01)  # a 4-cycle cannot give one edge 0.01 and the rest 0.25
    assert 0.01 < products[0] < 0.25


def test_models_map_to_the_combined_coefficient_bullet_needs():
    assert friction_target(0, 0.7) == 0.0 and friction_target(1, 0.7) == MAX_COMBINED_FRICTION
    assert friction_target(2, 0.7) == 0.7
    values = solve_values(np.array([0.5, 0.5]), [(0, 1)], {(0, 1): 0.0})
    assert np.isclose(values[0] * values[1], VALUE_FLOOR)
    assert applied_friction(1e3, 1e3) == MAX_COMBINED_FRICTION
