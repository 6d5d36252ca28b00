"""Interference in geometric mode: how far a part may go along a commanded motion before it enters another, and when to say so.

Pure numpy. The collision queries are the engine's (virdas_ros/physics/engine.py); here are the
decisions on their answers: the depths a motion may reach (``allowed_depths``), the largest
fraction of a motion that stays within them (``largest_free_fraction``, a bisection over a
depth query, started from the linear estimate ``secant_fraction``), the pose at a fraction of
a motion (``interpolate_pose``), the rest of a blocked motion slid along the contacts
(``slide_translation``), and the contact episodes that an interference event is raised for
once (``InterferenceEpisodes``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.joint_motion import rotation_matrix, rotation_vector

DEFAULT_TOLERANCE_M = 1.0e-4
"""Penetration a geometric motion may reach [m]: less than a 0.2 mm radial clearance, so a peg on a
hole's axis slides in, and more than Bullet's contact noise on faces that touch."""

DEFAULT_BISECTIONS = 8
"""Halvings of a blocked step: the part stops within 1/256 of that step's motion of the contact."""

DEPTH_NOISE_M = 1.0e-9
"""Bullet's depth of a face sliding along another at a constant depth varies by less than this [m]."""

DEFAULT_EPISODE_GAP_S = 0.1
"""A pair unblocked for longer than this [s] ends its contact episode: the next block is a new one."""


def allowed_depths(start_depths_m: Mapping[str, float], tolerance_m: float,
                   noise_m: float = DEPTH_NOISE_M) -> dict[str, float]:
    """The depth [m] each pair may reach: the tolerance, or the depth it starts at (within Bullet's noise) if deeper.

    A part that already overlaps another (placed so by the scene, or by a joint's snap) may move
    out of it or along it, not deeper; one that does not may touch it within the tolerance.
    """
    # Every allowance has the noise on top (a face slid along at the tolerance reads a hair deeper),
    # but a pair within the noise of the tolerance gets no more than that: an allowance grown by the
    # noise at every step would let a part held against a face ratchet into it.
    return {other: (depth if depth > tolerance_m + noise_m else tolerance_m) + noise_m
            for other, depth in start_depths_m.items()}


def within(depths_m: Mapping[str, float], allowed_m: Mapping[str, float], tolerance_m: float) -> bool:
    """Whether every pair's depth [m] is within its allowance (pairs without one: the tolerance)."""
    return all(depth <= allowed_m.get(other, tolerance_m) for other, depth in depths_m.items())


def secant_fraction(start_depths_m: Mapping[str, float], end_depths_m: Mapping[str, float],
                    allowed_m: Mapping[str, float], tolerance_m: float, shortfall: float = 0.01,
                    noise_m: float = DEPTH_NOISE_M) -> float:
    """The fraction of a motion at which the first pair reaches its allowed depth, were depths linear
    along it (a translation against a flat face): the guess a bisection tries first.

    Pairs not overlapping at the start count from depth 0 (they are apart by an unknown gap: the
    guess then stops short of the contact, never past it on a face). ``shortfall``: the guess is
    made this much (a fraction of itself) shorter, so that a face's slight curve does not undo it.
    A pair that starts deeper than the tolerance aims at its start depth, not at its allowance's noise;
    one that starts within ten times the noise of its aim stays (0), rather than creep towards it.
    """
    fraction = 1.0
    for other, end_m in end_depths_m.items():
        limit_m = allowed_m.get(other, tolerance_m)
        if end_m <= limit_m:
            continue
        aim_m = max(tolerance_m, limit_m - noise_m) if limit_m > tolerance_m else limit_m
        start_m = min(start_depths_m.get(other, 0.0), aim_m)
        if aim_m - start_m <= 10.0 * noise_m:  # at its aim already (held against the face): stays
            return 0.0
        fraction = min(fraction, (aim_m - start_m) / (end_m - start_m))
    return max(0.0, (1.0 - shortfall) * fraction)


def largest_free_fraction(free_at: Callable[[float], bool], bisections: int = DEFAULT_BISECTIONS,
                          guess: float | None = None) -> float:
    """The largest fraction s in [0, 1] of a motion found free, given that 0 is free and 1 is not.

    ``free_at(s)``: whether the pose at fraction s is within its allowed depths (one collision
    query). ``guess`` (e.g. ``secant_fraction``) is tried first and taken if free (0 is taken
    without a query); else the bisection halves [0, guess]. Conservative: the fraction returned was
    queried and found free (or is 0).
    """
    if bisections < 0:
        raise InputError(f"bisections must be >= 0, got {bisections}")
    free, blocked = 0.0, 1.0
    if guess is not None:
        if guess <= 0.0:
            return 0.0
        if guess < 1.0 and free_at(guess):
            return guess
        blocked = min(guess, 1.0)
    for _ in range(bisections):
        middle = 0.5 * (free + blocked)
        if free_at(middle):
            free = middle
        else:
            blocked = middle
    return free


def interpolate_pose(position0_m: np.ndarray, rotation0: np.ndarray, translation_m: np.ndarray,
                     rotation_vector_rad: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose (position (3,) [m], rotation (3, 3)) at ``fraction`` of a motion from (position0, rotation0)
    by ``translation_m`` and a turn ``rotation_vector_rad`` about the moving point (scene frame)."""
    return (position0_m + fraction * translation_m,
            rotation_matrix(fraction * np.asarray(rotation_vector_rad, dtype=float)) @ rotation0)


def motion_between(position0_m: np.ndarray, rotation0: np.ndarray, position1_m: np.ndarray,
                   rotation1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The translation [m] and rotation vector [rad] (scene frame) that take pose 0 to pose 1."""
    return position1_m - position0_m, rotation_vector(rotation1 @ rotation0.T)


def slide_translation(translation_m: np.ndarray, normals: Iterable[np.ndarray], passes: int = 3) -> np.ndarray:
    """``translation_m`` (3,) without its components into the contacts: what is left of a blocked
    motion slid along them. ``normals``: unit vectors from each obstacle towards the part.

    A component along a normal pointing away from the part (into the obstacle) is removed; the
    passes settle several contacts that share the motion (a peg on a hole's edge and its wall).
    """
    slid = np.array(translation_m, dtype=float)
    units = [np.asarray(n, dtype=float) / np.linalg.norm(n) for n in normals if np.linalg.norm(n) > 1e-12]
    for _ in range(passes):
        changed = False
        for normal in units:
            into = float(slid @ normal)
            if into < 0.0:
                slid -= into * normal
                changed = True
        if not changed:
            break
    return slid


@dataclass(frozen=True)
class InterferenceStart:
    """A contact episode that began: ``part`` was blocked by ``other`` (a part or "world") at ``time_s``."""

    part: str
    other: str
    time_s: float
    depth_m: float

    def text(self) -> str:
        return (f"interference: the hand asks {self.part!r} {1e3 * self.depth_m:.2f} mm into {self.other!r}; "
                "it stops at contact")


class InterferenceEpisodes:
    """The contact episodes of blocked pairs, so that an interference event is raised once per episode.

    ``update`` takes the pairs blocked at a step with their depths; a pair whose previous block is
    more than ``gap_s`` ago (or that was never blocked) starts an episode. A hand that keeps
    pushing a peg on a hole's bottom is blocked at every step: one episode, one event.
    """

    def __init__(self, gap_s: float = DEFAULT_EPISODE_GAP_S):
        if not (math.isfinite(gap_s) and gap_s >= 0.0):
            raise InputError(f"interference episode gap must be finite and >= 0, got {gap_s!r}")
        self.gap_s = float(gap_s)
        self._last_blocked_s: dict[tuple[str, str], float] = {}

    def update(self, time_s: float, blocked: Mapping[str, Mapping[str, float]]) -> list[InterferenceStart]:
        """``blocked``: part -> {other: depth [m]} at ``time_s``; returns the episodes that start with it."""
        started = []
        for part, others in blocked.items():
            for other, depth_m in others.items():
                key = (part, other)
                last_s = self._last_blocked_s.get(key)
                if last_s is None or time_s - last_s > self.gap_s:
                    started.append(InterferenceStart(part, other, float(time_s), float(depth_m)))
                self._last_blocked_s[key] = float(time_s)
        return started

    def active(self, time_s: float) -> list[tuple[str, str]]:
        """The pairs whose episode is still open at ``time_s``."""
        return [key for key, last_s in self._last_blocked_s.items() if time_s - last_s <= self.gap_s]

    def forget(self, part: str) -> None:
        """End ``part``'s episodes (released from the hand: a new grasp starts afresh)."""
        for key in [key for key in self._last_blocked_s if key[0] == part]:
            del self._last_blocked_s[key]
