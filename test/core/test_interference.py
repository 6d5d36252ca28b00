"""The pure parts of geometric-mode interference: allowed depths, bisection, interpolation, sliding, episodes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.interference import (
    InterferenceEpisodes, allowed_depths, interpolate_pose, largest_free_fraction, motion_between, secant_fraction,
    slide_translation, within,
)


def test_a_pair_may_reach_the_tolerance_or_stay_as_deep_as_it_starts():
    allowed = allowed_depths({"block": 0.0, "world": 2e-3, "lid": 1e-4 + 0.5e-9}, tolerance_m=1e-4, noise_m=1e-9)
    # within Bullet's noise on top; a pair at the tolerance within the noise gets no more (no ratchet)
    assert allowed == pytest.approx({"block": 1e-4 + 1e-9, "world": 2e-3 + 1e-9, "lid": 1e-4 + 1e-9}, abs=1e-15)
    assert within({"block": 0.9e-4, "world": 2e-3}, allowed, 1e-4)
    assert not within({"block": 1.1e-4}, allowed, 1e-4)
    assert not within({"world": 2.001e-3}, allowed, 1e-4)  # deeper than it started
    assert not within({"lid": 2e-4}, allowed, 1e-4)  # a pair met on the way: the tolerance
    assert within({}, allowed, 1e-4)


@pytest.mark.parametrize("contact", [0.0, 0.1234, 0.5, 0.999])
def test_the_bisection_stops_within_its_resolution_before_the_contact_and_never_past_it(contact):
    queried = []

    def free_at(s):
        queried.append(s)
        return s <= contact

    fraction = largest_free_fraction(free_at, bisections=10)
    assert fraction <= contact
    assert contact - fraction <= 2.0 ** -10
    assert len(queried) == 10
    assert free_at(fraction)  # what it returns was found free (or is the free start)


def test_the_bisection_with_no_halvings_does_not_move_and_a_negative_count_is_an_error():
    assert largest_free_fraction(lambda s: True, bisections=0) == 0.0
    with pytest.raises(InputError, match="bisections"):
        largest_free_fraction(lambda s: True, bisections=-1)


def test_a_free_guess_is_taken_with_one_query_and_a_blocked_one_bounds_the_bisection():
    queried = []

    def free_at(s):
        queried.append(s)
        return s <= 0.3

    assert largest_free_fraction(free_at, bisections=8, guess=0.25) == 0.25 and queried == [0.25]
    queried.clear()
    fraction = largest_free_fraction(free_at, bisections=8, guess=0.5)
    assert queried[0] == 0.5 and len(queried) == 9 and all(s <= 0.5 for s in queried)
    assert 0.3 - 0.5 / 256 <= fraction <= 0.3
    queried.clear()
    assert largest_free_fraction(free_at, bisections=8, guess=0.0) == 0.0 and queried == []  # held at contact


def test_the_secant_guess_meets_a_face_where_a_translation_reaches_the_allowed_depth():
    # 0.1 mm deep at the start, 0.5 mm at the end, 0.3 mm allowed: half way (less the shortfall)
    assert secant_fraction({"wall": 1e-4}, {"wall": 5e-4}, {"wall": 3e-4}, 1e-4, shortfall=0.0, noise_m=0.0) == pytest.approx(0.5)
    assert secant_fraction({"wall": 1e-4}, {"wall": 5e-4}, {"wall": 3e-4}, 1e-4, noise_m=0.0) == pytest.approx(0.495)
    # the aim is the allowance less the noise on it
    assert secant_fraction({"wall": 1e-4}, {"wall": 5e-4}, {"wall": 3e-4 + 1e-9}, 1e-4, shortfall=0.0) == pytest.approx(0.5)
    # a pair met on the way counts from 0: never past the face when the gap is unknown
    assert secant_fraction({}, {"wall": 4e-4}, {}, 1e-4, shortfall=0.0) == pytest.approx(0.25)
    # already at its allowed depth (held against the face): no motion into it
    assert secant_fraction({"wall": 1e-4}, {"wall": 3e-4}, allowed_depths({"wall": 1e-4}, 1e-4), 1e-4) == 0.0
    # a pair that started 2 mm deep aims at that depth, not into its allowance's noise: it does not ratchet in
    assert secant_fraction({"wall": 2e-3}, {"wall": 3e-3}, allowed_depths({"wall": 2e-3}, 1e-4), 1e-4) == 0.0
    # within ten times the noise of the aim: stays, rather than creep towards it a step at a time
    assert secant_fraction({"wall": 1e-4 - 5e-9}, {"wall": 3e-4}, allowed_depths({"wall": 1e-4 - 5e-9}, 1e-4), 1e-4) == 0.0
    # the first pair to reach its limit decides; pairs within theirs do not count
    assert secant_fraction({}, {"wall": 4e-4, "floor": 2e-4, "lid": 0.5e-4}, {}, 1e-4, shortfall=0.0) == pytest.approx(0.25)


def test_a_pose_interpolated_along_a_motion_ends_where_the_motion_does():
    rng = np.random.default_rng(20030701)
    for _ in range(20):
        start_m = rng.normal(size=3)
        start = Rotation.random(random_state=rng).as_matrix()
        end_m = start_m + rng.normal(scale=0.01, size=3)
        end = Rotation.from_rotvec(rng.normal(scale=0.3, size=3)).as_matrix() @ start
        translation_m, turn_rad = motion_between(start_m, start, end_m, end)
        position_m, rotation = interpolate_pose(start_m, start, translation_m, turn_rad, 1.0)
        assert np.allclose(position_m, end_m, atol=1e-12) and np.allclose(rotation, end, atol=1e-9)
        position_m, rotation = interpolate_pose(start_m, start, translation_m, turn_rad, 0.0)
        assert np.allclose(position_m, start_m) and np.allclose(rotation, start)
        # half way: half the translation and half the angle about the same axis
        position_m, rotation = interpolate_pose(start_m, start, translation_m, turn_rad, 0.5)
        assert np.allclose(position_m, start_m + 0.5 * translation_m)
        half = Rotation.from_matrix(rotation @ start.T).as_rotvec()
        assert np.allclose(half, 0.5 * turn_rad, atol=1e-9)


def test_a_blocked_translation_keeps_only_what_slides_along_the_contacts():
    # into a floor (normal up): the downward part is removed, the sideways part kept
    assert np.allclose(slide_translation([0.3, 0.1, -0.5], [[0.0, 0.0, 1.0]]), [0.3, 0.1, 0.0])
    # away from the contact: nothing removed
    assert np.allclose(slide_translation([0.3, 0.0, 0.5], [[0.0, 0.0, 1.0]]), [0.3, 0.0, 0.5])
    # into a corner of floor and wall: only the motion along the edge is left
    slid = slide_translation([-0.2, 0.4, -0.5], [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    assert np.allclose(slid, [0.0, 0.4, 0.0])
    # a normal not of unit length counts by its direction; a zero one is ignored
    assert np.allclose(slide_translation([0.0, 0.0, -1.0], [[0.0, 0.0, 5.0], [0.0, 0.0, 0.0]]), 0.0)


def test_a_slanted_pair_of_contacts_leaves_no_motion_into_either():
    normals = [np.array([0.0, 0.6, 0.8]), np.array([0.0, -0.6, 0.8])]  # a V groove
    slid = slide_translation([0.2, 0.1, -1.0], normals, passes=20)
    assert all(slid @ n >= -1e-9 for n in normals)
    assert slid[0] == pytest.approx(0.2)


def test_an_interference_episode_is_reported_once_while_the_hand_keeps_pushing():
    episodes = InterferenceEpisodes(gap_s=0.1)
    starts = [episodes.update(0.001 * k, {"peg": {"block": 1e-3}}) for k in range(500)]
    assert [len(s) for s in starts].count(1) == 1 and sum(len(s) for s in starts) == 1
    first = starts[0][0]
    assert (first.part, first.other, first.time_s, first.depth_m) == ("peg", "block", 0.0, 1e-3)
    assert episodes.active(0.55) == [("peg", "block")]
    # a pause shorter than the gap is the same episode, a longer one ends it
    assert episodes.update(0.58, {"peg": {"block": 1e-3}}) == []
    assert episodes.active(0.70) == []
    again = episodes.update(0.70, {"peg": {"block": 2e-3, "world": 1e-3}})
    assert sorted((s.other, s.depth_m) for s in again) == [("block", 2e-3), ("world", 1e-3)]


def test_a_released_part_starts_its_next_episode_afresh_and_a_bad_gap_is_an_error():
    episodes = InterferenceEpisodes(gap_s=1.0)
    episodes.update(0.0, {"peg": {"block": 1e-3}, "lid": {"block": 1e-3}})
    episodes.forget("peg")
    assert [s.part for s in episodes.update(0.01, {"peg": {"block": 1e-3}, "lid": {"block": 1e-3}})] == ["peg"]
    for gap in (-1.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="gap"):
            InterferenceEpisodes(gap)
