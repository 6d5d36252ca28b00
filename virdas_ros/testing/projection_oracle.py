"""The test oracle of design B's projection: ``LoopProjectionSolver``, joint by joint in Python.

``virdas_ros.physics.projection.ProjectionSolver`` computes the same rows batched (and compiled);
test/physics/test_reference_engine.py holds the two to the same results on all eight joint types.
"""

from __future__ import annotations

import numpy as np

from virdas_ros.core.joint_motion import ROTATION_ROW_COUNT, cross3, equality_rows, limit_rows, rotation_matrix
from virdas_ros.physics.bodies import Body
from virdas_ros.physics.joints import BodyStates, JointRecord, ProjectionReport, ProjectionRows, joint_anchor_poses


class LoopProjectionSolver:
    """Design B, joint by joint in Python: the readable specification of ``ProjectionSolver``
    (which computes the same rows batched) and its test oracle."""

    def __init__(self, limit_margin_m: float = 1e-4, regularization: float = 1e-10):
        self.limit_margin_m = limit_margin_m
        self.regularization = regularization

    def _rows(self, records: list[JointRecord], states: BodyStates, bodies: list[Body],
              mobile: set[int] | None) -> ProjectionRows:
        columns: dict[int, int] = {}
        for record in records:
            for index in (record.parent_index, record.child_index):
                if index is not None and not bodies[index].fixed and (mobile is None or index in mobile):
                    columns.setdefault(index, len(columns))
        all_errors, limits, rotation_flags, owners = [], [], [], []
        for record in records:
            parent_anchor, child_anchor = joint_anchor_poses(record, states)
            errors, rows = equality_rows(record.joint.type, parent_anchor, child_anchor)
            limit_errors, lim_rows = limit_rows(record.joint, parent_anchor, child_anchor, self.limit_margin_m)
            stacked = np.vstack([rows, lim_rows]) if len(lim_rows) else rows
            if len(stacked) == 0:
                continue
            flags = np.zeros(len(stacked), bool)
            flags[:ROTATION_ROW_COUNT[record.joint.type]] = True
            limit_flags = np.zeros(len(stacked), bool)
            limit_flags[len(errors):] = True
            all_errors.append(np.concatenate([errors, limit_errors]) if len(limit_errors) else errors)
            limits.append(limit_flags)
            rotation_flags.append(flags)
            owners.append((record, stacked, child_anchor[:3, 3]))
        m = sum(len(e) for e in all_errors)
        jacobian = np.zeros((m, 6 * len(columns)))
        row = 0
        for record, stacked, origin in owners:
            count = len(stacked)
            for index, sign in ((record.child_index, 1.0), (record.parent_index, -1.0)):
                if index is None or index not in columns:
                    continue
                lever = origin - states.positions[index]
                block = np.empty((count, 6))
                block[:, :3] = stacked[:, :3] + cross3(lever, stacked[:, 3:])
                block[:, 3:] = stacked[:, 3:]
                column = 6 * columns[index]
                jacobian[row:row + count, column:column + 6] += sign * block
            row += count
        if m == 0:
            return ProjectionRows(np.zeros(0), jacobian, np.zeros(0, bool), np.zeros(0, bool), columns)
        return ProjectionRows(np.concatenate(all_errors), jacobian, np.concatenate(limits), np.concatenate(rotation_flags),
                              columns)

    @staticmethod
    def _inverse_mass(columns: dict[int, int], states: BodyStates, bodies: list[Body]) -> np.ndarray:
        """Block-diagonal inverse mass (6k, 6k) in the scene frame, twist order (omega, v)."""
        inverse = np.zeros((6 * len(columns), 6 * len(columns)))
        for index, column in columns.items():
            rotation = states.rotations[index]
            block = 6 * column
            inverse[block:block + 3, block:block + 3] = (rotation * bodies[index].inverse_inertia_principal) @ rotation.T
            inverse[block + 3:block + 6, block + 3:block + 6] = np.eye(3) * bodies[index].inverse_mass_per_kg
        return inverse

    def _solve(self, matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        scale = max(float(np.mean(np.diag(matrix))), 1e-30)
        regularized = matrix + self.regularization * scale * np.eye(len(rhs))
        try:
            return np.linalg.solve(regularized, rhs)
        except np.linalg.LinAlgError:
            return np.linalg.lstsq(regularized, rhs, rcond=None)[0]

    def project(self, records: list[JointRecord], states: BodyStates, bodies: list[Body], timestep_s: float,
                velocities: bool = True, mobile: set[int] | None = None, measure: bool = False) -> ProjectionReport:
        """Project ``states`` (modified in place) onto the joints; report errors before (and, with
        ``measure``, after: it costs a second evaluation of all rows)."""
        report = ProjectionReport()
        if not records:
            return report
        rows = self._rows(records, states, bodies, mobile)
        if rows.errors.size == 0:
            return report
        equality = ~rows.is_limit
        report.before_m = float(np.max(np.abs(rows.errors[equality & ~rows.is_rotation]), initial=0.0))
        report.before_rad = float(np.max(np.abs(rows.errors[equality & rows.is_rotation]), initial=0.0))
        if not rows.columns:
            return report
        inverse_mass = self._inverse_mass(rows.columns, states, bodies)
        order = sorted(rows.columns, key=rows.columns.__getitem__)
        if velocities:
            twist = np.concatenate([np.concatenate([states.angular[i], states.linear[i]]) for i in order])
            relative = rows.jacobian @ twist
            # one-sided limit rows: act only when the coordinate would leave the range this step
            target = np.zeros_like(relative)
            positive_error = np.maximum(rows.errors, 0.0)
            active = equality | (relative * timestep_s + positive_error < 0.0)
            target[rows.is_limit] = -positive_error[rows.is_limit] / timestep_s
            impulse = np.zeros(0)
            weighted = np.zeros((len(twist), 0))
            for _ in range(2):
                if not np.any(active):
                    break
                jac = rows.jacobian[active]
                weighted = inverse_mass @ jac.T
                impulse = self._solve(jac @ weighted, target[active] - relative[active])
                pulling = rows.is_limit[active] & (impulse < 0)
                if not np.any(pulling):
                    break
                active_indices = np.flatnonzero(active)
                active[active_indices[pulling]] = False
            twist = twist + weighted @ impulse
            for index in order:
                block = 6 * rows.columns[index]
                states.angular[index] = twist[block:block + 3]
                states.linear[index] = twist[block + 3:block + 6]
        # positions: one Gauss-Newton step on the violated rows (equalities and crossed limits)
        violated = equality | (rows.errors < 0.0)
        jac = rows.jacobian[violated]
        weighted = inverse_mass @ jac.T
        multipliers = self._solve(jac @ weighted, -rows.errors[violated])
        displacement = weighted @ multipliers
        for index in order:
            block = 6 * rows.columns[index]
            states.rotations[index] = rotation_matrix(displacement[block:block + 3]) @ states.rotations[index]
            states.positions[index] = states.positions[index] + displacement[block + 3:block + 6]
        if not measure:
            report.after_m, report.after_rad = float("nan"), float("nan")
            return report
        after = self._rows(records, states, bodies, mobile)
        report.after_m = float(np.max(np.abs(after.errors[~after.is_limit & ~after.is_rotation]), initial=0.0))
        report.after_rad = float(np.max(np.abs(after.errors[~after.is_limit & after.is_rotation]), initial=0.0))
        return report


__all__ = ("LoopProjectionSolver",)
