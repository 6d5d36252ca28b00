"""The two joint designs' shared records: a joint's anchor frames on its parent and child, the bodies'
states, and the joints' errors; the designs are ``physics/projection.py`` and ``physics/chain_design.py``.

Both start from a ``JointRecord``: the joint's anchor frame attached to the parent and to the
child (``virdas_ros.core.joint_motion``). Design B ("projection") lets PyBullet step the parts
freely and then removes, with one mass-weighted least-squares solve over all joints, the
constrained part of the velocities (an impulse) and of the positions (a displacement): the
post-stabilization of Cline and Pai. Design A ("chain") realizes each joint as a multibody of
light massless-ish links with native prismatic/revolute/spherical joints between two
JOINT_FIXED user constraints (to the parent and to the child), so PyBullet's own solver holds it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from virdas_ros.core.joint_motion import (
    ROTATION_ROW_COUNT, JointDef, equality_rows,
)

JOINT_DESIGNS = ("projection", "chain")
# Chosen by bench/run_all.py (see bench/report.md, "Choice"): under vigorous dragging of the mechanism only the
# (batched) projection design holds the joints within 0.1 mm and 0.1 deg at 1 kHz; the chain design drifts by
# millimetres at every rate. It costs more per step; the node lags and warns when it cannot keep up.
DEFAULT_JOINT_DESIGN = "projection"


@dataclass
class BodyStates:
    """States of all bodies, principal frames in the scene frame: positions (n, 3) [m],
    rotations (n, 3, 3), linear (n, 3) [m/s] and angular (n, 3) [rad/s] velocities."""

    positions: np.ndarray
    rotations: np.ndarray
    linear: np.ndarray
    angular: np.ndarray

    def pose(self, index: int | None) -> np.ndarray:
        pose = np.eye(4)
        if index is not None:
            pose[:3, :3] = self.rotations[index]
            pose[:3, 3] = self.positions[index]
        return pose

    def copy(self) -> BodyStates:
        return BodyStates(self.positions.copy(), self.rotations.copy(), self.linear.copy(), self.angular.copy())


@dataclass
class JointRecord:
    """A realized joint: ``anchor2parent`` (4, 4) in the parent's principal frame (the scene frame
    when the parent is the world), ``anchor2child`` (4, 4) in the child's principal frame."""

    joint: JointDef
    parent_index: int | None
    child_index: int
    anchor2parent: np.ndarray
    anchor2child: np.ndarray
    chain: ChainHandle | None = None


@dataclass
class ChainHandle:
    """PyBullet ids of one design-A joint: the chain multibody and its user constraints."""

    body_id: int
    constraint_ids: list[int]
    link_types: list[int]


@dataclass
class ProjectionReport:
    """Largest joint errors before and after a projection, translation [m] and rotation [rad]."""

    before_m: float = 0.0
    before_rad: float = 0.0
    after_m: float = 0.0
    after_rad: float = 0.0


@dataclass
class ProjectionRows:
    """The rows of a projection: their errors, their Jacobian and which are limits and rotations."""

    errors: np.ndarray
    jacobian: np.ndarray  # (m, 6 * n_mobile), twist order (omega, v) per body at its COM
    is_limit: np.ndarray  # (m,) bool
    is_rotation: np.ndarray  # (m,) bool
    columns: dict[int, int] = field(default_factory=dict)


def joint_anchor_poses(record: JointRecord, states: BodyStates) -> tuple[np.ndarray, np.ndarray]:
    """(parent_anchor2world, child_anchor2world), both (4, 4)."""
    return states.pose(record.parent_index) @ record.anchor2parent, states.pose(record.child_index) @ record.anchor2child


def joint_errors(record: JointRecord, states: BodyStates) -> tuple[float, float]:
    """Largest translation [m] and rotation [rad] violation of one joint's bilateral constraints."""
    parent_anchor, child_anchor = joint_anchor_poses(record, states)
    errors, _ = equality_rows(record.joint.type, parent_anchor, child_anchor)
    n_rotation = ROTATION_ROW_COUNT[record.joint.type]
    translation_m = float(np.max(np.abs(errors[n_rotation:]), initial=0.0))
    rotation_rad = float(np.max(np.abs(errors[:n_rotation]), initial=0.0))
    return translation_m, rotation_rad
