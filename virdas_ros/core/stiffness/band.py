"""The tuning band: beta / alpha of the part's displacement against the hand's, over a settled window."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.stiffness.law import BandStatus


@dataclass(frozen=True)
class BandEvaluation:
    """One comparison of the part's actual displacement beta with the commanded displacement alpha.

    ``alpha``: length of the commanded displacement (after projection on the free motion,
    if one was given), m or rad; ``beta``: the actual displacement projected on the
    commanded direction; ``ratio = beta / alpha`` (NaN when not evaluated);
    ``free_fraction``: share of the command inside the free motion (1 without a basis).
    """

    status: BandStatus
    ratio: float
    alpha: float
    beta: float
    free_fraction: float
    direction: np.ndarray
    expected_ratio: float = math.nan
    """The ratio a free part following the hand under the same coupling would have over the same
    window (NaN if not known); far from 1, the window was a transient and is not evaluated."""


def settled_evaluation(evaluation: BandEvaluation, expected_displacement: np.ndarray,
                       tolerance: float) -> BandEvaluation:
    """``evaluation`` if its window is settled, else "not_evaluated" (ratio kept, for the record).

    ``expected_displacement`` (3,): the displacement over the same window of a free part that
    follows the hand under the same coupling (see :class:`_Follower`). Its ratio on the commanded
    direction is the ratio the coupling's dynamics alone give: lag while the hand accelerates,
    lead while it brakes and, with a loop delay, the part running ahead of the stale state the
    spring reacts to. When that ratio is off 1 by more than ``tolerance``, the part's ratio over
    the window measures the transient, not whether the spring is too stiff or too soft (lowering
    the stiffness makes the lead at a stop larger, not smaller), so the paper's rule, which
    compares the displacement a force produced, is not applied to it. "wrong_direction" and
    "not_evaluated" pass unchanged.
    """
    if evaluation.status in ("not_evaluated", "wrong_direction"):
        return evaluation
    expected = float(np.asarray(expected_displacement, dtype=float) @ evaluation.direction) / evaluation.alpha
    if not math.isfinite(expected) or abs(expected - 1.0) > tolerance:
        return BandEvaluation("not_evaluated", evaluation.ratio, evaluation.alpha, evaluation.beta,
                              evaluation.free_fraction, evaluation.direction, expected)
    return BandEvaluation(evaluation.status, evaluation.ratio, evaluation.alpha, evaluation.beta,
                          evaluation.free_fraction, evaluation.direction, expected)


def _check_basis(basis: object, what: str) -> np.ndarray:
    try:
        array = np.asarray(basis, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be numeric, got {basis!r}") from exc
    if array.ndim == 1 and array.shape == (0,):
        array = array.reshape(0, 3)
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] > 3:
        raise InputError(f"{what} must have shape (k, 3) with 0 <= k <= 3, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{what} must be finite, got {array.tolist()}")
    if array.shape[0] and not np.allclose(array @ array.T, np.eye(array.shape[0]), atol=1e-6):
        raise InputError(f"{what} rows must be orthonormal, got {array.tolist()}")
    return array


def evaluate_band(
    commanded: np.ndarray,
    actual: np.ndarray,
    min_commanded: float,
    free_basis: np.ndarray | None = None,
    band: tuple[float, float] = (0.8, 1.1),
    free_fraction_min: float = 0.5,
    orthogonal_cos_max: float = 0.5,
    moved_fraction_min: float = 0.25,
) -> BandEvaluation:
    """Classify ``beta / alpha`` for a commanded (3,) and an actual (3,) displacement (m, or rotation vectors in rad).

    - ``|commanded| < min_commanded``: "not_evaluated" (the hand barely moved; alpha ~ 0).
    - With ``free_basis`` (k, 3) orthonormal rows spanning the part's free motion (k = 0: no
      free motion), the command is projected on it; if less than ``free_fraction_min`` of it
      is free, "wrong_direction" (the joint blocks the commanded direction). Otherwise alpha
      and the direction are those of the projected command.
    - ``ratio < band[0]``: "wrong_direction" if the part did move (``|actual| >= moved_fraction_min * alpha``) but
      roughly sideways (between 60 and 120 deg from the command, ``|beta| < orthogonal_cos_max * |actual|``);
      else "below" (too soft: lagging, held back, or recoiling).
    - ``ratio > band[1]``: "above"; otherwise "in".
    """
    commanded = np.asarray(commanded, dtype=float)
    actual = np.asarray(actual, dtype=float)
    length = float(np.linalg.norm(commanded))
    if length < min_commanded or length == 0.0:
        return BandEvaluation("not_evaluated", math.nan, length, math.nan, math.nan, np.zeros(3))
    free_fraction = 1.0
    command = commanded
    if free_basis is not None:
        command = free_basis.T @ (free_basis @ commanded)
        free_fraction = float(np.linalg.norm(command)) / length
    if free_fraction < free_fraction_min:
        direction = commanded / length
        beta = float(actual @ direction)
        return BandEvaluation("wrong_direction", beta / length, length, beta, free_fraction, direction)
    alpha = float(np.linalg.norm(command))
    direction = command / alpha
    beta = float(actual @ direction)
    ratio = beta / alpha
    status: BandStatus
    if ratio < band[0]:
        actual_length = float(np.linalg.norm(actual))
        moved = actual_length >= moved_fraction_min * alpha
        sideways = abs(beta) < orthogonal_cos_max * actual_length
        status = "wrong_direction" if moved and sideways else "below"
    elif ratio > band[1]:
        status = "above"
    else:
        status = "in"
    return BandEvaluation(status, ratio, alpha, beta, free_fraction, direction)


# -- controller data ------------------------------------------------------------------------


@dataclass(frozen=True)
class FreeMotion:
    """The part's free motion from its joints, world frame, for telling a blocked command from a soft spring.

    ``translation_basis_world`` (k, 3), ``rotation_basis_world`` (j, 3): orthonormal rows
    spanning the free translations and rotation axes; None = unknown (no projection).
    """

    translation_basis_world: np.ndarray | None = None
    rotation_basis_world: np.ndarray | None = None
