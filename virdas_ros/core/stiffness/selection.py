"""Choosing the stiffness at a grasp: the part's own history, the other space's, or the experience table."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from virdas_ros.core.stiffness.law import SelectionSource, SpringKind


@dataclass
class PartHistory:
    """History stiffnesses of one part in the scene; 0 means none.

    ``h1``/``h2``: translational spring, free/constrained space (N/m); ``hs1``/``hs2``: the
    torsion spring (N m/rad), selected by the same rule.
    """

    h1_n_per_m: float = 0.0
    h2_n_per_m: float = 0.0
    hs1_nm_per_rad: float = 0.0
    hs2_nm_per_rad: float = 0.0

    FIELDS: ClassVar[dict[tuple[SpringKind, bool], str]] = {
        ("force", False): "h1_n_per_m", ("force", True): "h2_n_per_m",
        ("torque", False): "hs1_nm_per_rad", ("torque", True): "hs2_nm_per_rad",
    }
    """The field of each (spring, constrained space)."""

    def stiffness(self, kind: SpringKind, constrained: bool) -> float:
        """The history stiffness of one spring in one space (0: none)."""
        return float(getattr(self, self.FIELDS[(kind, constrained)]))

    def set_stiffness(self, kind: SpringKind, constrained: bool, stiffness: float) -> None:
        setattr(self, self.FIELDS[(kind, constrained)], stiffness)


@dataclass(frozen=True)
class Selection:
    """Outcome of the selection rule for one space: the stiffness to use and the new history values."""

    stiffness: float
    history_same: float
    history_other: float
    source: SelectionSource


def select_stiffness(history_same: float, history_other: float, table_stiffness: float) -> Selection:
    """The paper's rule on grasp, for the space the part is in ("same") and the other one.

    Free space (same = H1, other = H2, table = C1_m), constrained space the mirror image
    (same = H2, other = H1, table = C2_m), exactly as written:

    1. ``H_same != 0``: use it; nothing changes.
    2. else ``H_other != 0``: use it and set ``H_same`` to it.
    3. else use the table stiffness of the part's mass class and set ``H_same`` to it.

    ``H_other`` is never changed.
    """
    if history_same != 0.0:
        return Selection(history_same, history_same, history_other, "history")
    if history_other != 0.0:
        return Selection(history_other, history_other, history_other, "other_history")
    return Selection(table_stiffness, table_stiffness, history_other, "table")


# -- the band evaluation --------------------------------------------------------------------
