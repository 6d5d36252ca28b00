"""Joint design B, post-step projection: after PyBullet's free step, one mass-weighted least-squares
solve over every joint's rows removes the constrained part of the velocities (an impulse) and of the
positions (a displacement), the post-stabilization of Cline and Pai. The rows of all joints are
evaluated at once from per-type templates; up to ``SPARSE_ROWS`` rows a compiled kernel
(``physics/projection_kernel.py``) computes them and both solves, above that numpy works on sparse
matrices. ``virdas_ros/testing/projection_oracle.py`` is its per-joint reference.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from virdas_ros.core.joint_motion import (
    AXIAL_COORDINATE_TYPES, PLANE_COORDINATE_TYPES, cross3, rotation_vector,
)
from virdas_ros.physics import projection_kernel
from virdas_ros.physics.bodies import Body
from virdas_ros.physics.joints import BodyStates, JointRecord, ProjectionReport, ProjectionRows


# Design B batched: every joint's rows from templates, evaluated for all joints at once.
# An equality row is (kind, slot): 0 rotation lock (scene axis ``slot``, error the relative rotation
# vector), 1 axis alignment (parent anchor axis ``slot``, error along z_p x z_c), 2 cylinder axis
# in the plane (x_c x z_p, error x_c . z_p), 3 translation along scene axis ``slot``, 4 translation
# along parent anchor axis ``slot``: exactly the rows of ``equality_rows``, in its order.
_ROW_TEMPLATES: dict[str, tuple[tuple[int, int], ...]] = {
    "fixed": ((0, 0), (0, 1), (0, 2), (3, 0), (3, 1), (3, 2)),
    "revolute": ((1, 0), (1, 1), (3, 0), (3, 1), (3, 2)),
    "prismatic": ((0, 0), (0, 1), (0, 2), (4, 0), (4, 1)),
    "cylindrical": ((1, 0), (1, 1), (4, 0), (4, 1)),
    "spherical": ((3, 0), (3, 1), (3, 2)),
    "planar": ((1, 0), (1, 1), (4, 2)),
    "cylinder_plane": ((2, 0), (4, 2)),
    "sphere_plane": ((4, 2),),
}
# where a row's direction lives in the per-joint vector table: scene axes 0-2, parent axes 3-5, x_c x z_p 6
_DIRECTION_SLOT = {0: lambda s: s, 1: lambda s: 3 + s, 2: lambda s: 6, 3: lambda s: s, 4: lambda s: 3 + s}
# and its error's "measure" vector: relative rotation vector 0, z_p x z_c 1, anchor offset 2 (kind 2: special)
_MEASURE_SLOT = {0: 0, 1: 1, 2: 0, 3: 2, 4: 2}
# limit candidates: the quantity a bound applies to
_AXIAL, _PLANE, _ANGLE = projection_kernel.AXIAL, projection_kernel.PLANE, projection_kernel.ANGLE
# Above this many rows the projection works on sparse matrices (many independent joints: large scenes).
SPARSE_ROWS = 96
_EYE3_ROWS = np.eye(3)
_JOINT_OF = operator.attrgetter("joint")


def _batched_rotation_vectors(relative: np.ndarray) -> np.ndarray:
    """Rotation vectors (k, 3) of rotation matrices (k, 3, 3), as ``rotation_vector`` computes them."""
    trace = relative[:, 0, 0] + relative[:, 1, 1] + relative[:, 2, 2]
    angle = np.arccos(np.clip((trace - 1.0) * 0.5, -1.0, 1.0))
    skew = np.stack([relative[:, 2, 1] - relative[:, 1, 2], relative[:, 0, 2] - relative[:, 2, 0],
                     relative[:, 1, 0] - relative[:, 0, 1]], axis=1)
    small = angle < 1e-6
    scale = np.where(small, 0.5, angle / (2.0 * np.sin(np.where(small, 1.0, angle))))
    vectors = scale[:, None] * skew
    for k in np.flatnonzero(np.pi - angle < 1e-4):  # near a half turn: rare, the scalar formula
        vectors[k] = rotation_vector(relative[k])
    return vectors


def _batched_rotation_matrices(vectors: np.ndarray) -> np.ndarray:
    """Rotation matrices (k, 3, 3) of rotation vectors (k, 3) [rad] (Rodrigues)."""
    angle = np.sqrt(np.einsum("ij,ij->i", vectors, vectors))
    safe = np.where(angle < 1e-12, 1.0, angle)
    axis = vectors / safe[:, None]
    skew = np.zeros((len(vectors), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = axis[:, 2], -axis[:, 1], axis[:, 0]
    sine = np.where(angle < 1e-12, 0.0, np.sin(angle))[:, None, None]
    versine = np.where(angle < 1e-12, 0.0, 1.0 - np.cos(angle))[:, None, None]
    return np.eye(3) + sine * skew + versine * (skew @ skew)


@dataclass
class _Plan:
    """The constant structure of one set of joints: per row its joint, template and Jacobian columns."""

    records: list
    joints: list
    mobile: frozenset | None
    columns: dict[int, int]
    order: np.ndarray  # body index of each column
    parent: np.ndarray  # (J,) padded body index of each joint's parent (n: the world / a fixed part)
    child: np.ndarray
    anchor2parent: np.ndarray  # (J, 4, 4)
    anchor2child: np.ndarray
    row_joint: np.ndarray  # (R,) equality rows then limit candidates
    row_direction: np.ndarray  # (E,) slot in the vector table (equality rows)
    row_measure: np.ndarray  # (E,)
    row_special: np.ndarray  # (E,) bool: kind 2
    is_rotation: np.ndarray  # (R,)
    limit_joint: np.ndarray  # (L,)
    limit_quantity: np.ndarray  # (L,)
    limit_bound: np.ndarray  # (L,)
    limit_sign: np.ndarray  # (L,) +1 lower bound, -1 upper bound
    limit_cylinder_plane: np.ndarray  # (L,) bool: the angle is about the child's x
    scatter_rows: np.ndarray  # (R, 12)
    scatter_columns: np.ndarray  # (R, 12)
    inverse_mass: np.ndarray  # (k,)
    inverse_inertia_principal: np.ndarray  # (k, 3)
    column_of: np.ndarray  # (n + 1,) each body's column block; k for the world, fixed and held-still parts
    parent_rotation: np.ndarray = field(init=False)  # (J, 3, 3) anchor2parent's rotation, contiguous (the kernel)
    parent_offset: np.ndarray = field(init=False)  # (J, 3)
    child_rotation: np.ndarray = field(init=False)
    child_offset: np.ndarray = field(init=False)
    kernel_rows: tuple = field(init=False)  # the row arguments of projection_kernel.rows and .project, in order
    kernel_arguments: tuple | None = field(init=False, default=None)  # ProjectionSolver.kernel_arguments, once made

    def __post_init__(self) -> None:
        self.parent_rotation = np.ascontiguousarray(self.anchor2parent[:, :3, :3]).reshape(-1, 3, 3)
        self.parent_offset = np.ascontiguousarray(self.anchor2parent[:, :3, 3]).reshape(-1, 3)
        self.child_rotation = np.ascontiguousarray(self.anchor2child[:, :3, :3]).reshape(-1, 3, 3)
        self.child_offset = np.ascontiguousarray(self.anchor2child[:, :3, 3]).reshape(-1, 3)
        self.kernel_rows = (self.parent, self.child, self.parent_rotation, self.parent_offset, self.child_rotation,
                            self.child_offset, self.row_joint, self.row_direction, self.row_measure, self.row_special,
                            self.is_rotation, self.limit_joint, self.limit_quantity, self.limit_bound, self.limit_sign,
                            self.limit_cylinder_plane, self.column_of)


class ProjectionSolver:
    """Design B: velocity and position projection onto all joints at once (mass-weighted), batched.

    The rows of all joints are evaluated together from per-type templates (no Python loop over
    joints), the constant structure is planned once per set of joints, and the inverse mass is
    applied block by block; one dense solve per projection. Same results as the joint-by-joint
    ``virdas_ros.testing.projection_oracle.LoopProjectionSolver``, its readable specification.
    """

    def __init__(self, limit_margin_m: float = 1e-4, regularization: float = 1e-10, compiled: bool = True):
        self.limit_margin_m = limit_margin_m
        self.regularization = regularization
        # the numba kernel (projection_kernel) for scenes on the dense path; False: numpy throughout
        self.compiled = compiled
        self._plans: list[_Plan] = []
        if compiled:
            # Load the machine code now (0.2 s from numba's cache), not at the first jointed step:
            # a running physics node would stall that long the moment a joint forms.
            projection_kernel.warm_up()

    def forget_plans(self) -> None:
        """Drop the plans made so far (the bodies' masses or fixedness changed)."""
        self._plans = []

    def _uses_kernel(self, plan: _Plan) -> bool:
        return self.compiled and len(plan.row_joint) <= SPARSE_ROWS

    def kernel_arguments(self, records: list[JointRecord], bodies: list[Body], n: int) -> tuple | None:
        """The arguments after the states of ``projection_kernel.project`` for ``records`` (every moving
        body mobile, velocities projected) up to ``velocities``, which the caller passes; None where
        ``project`` would not take the kernel."""
        plan = self._plan(records, bodies, n, None)
        if not self._uses_kernel(plan):
            return None
        if plan.kernel_arguments is None:
            plan.kernel_arguments = (*plan.kernel_rows, plan.order, plan.inverse_mass, plan.inverse_inertia_principal,
                                     self.limit_margin_m)
        return plan.kernel_arguments

    def _plan(self, records: list[JointRecord], bodies: list[Body], n: int, mobile: set[int] | None) -> _Plan:
        frozen = None if mobile is None else frozenset(mobile)
        for plan in self._plans:
            if (plan.mobile == frozen and len(plan.records) == len(records)
                    and all(map(operator.is_, plan.records, records))
                    and all(map(operator.is_, plan.joints, map(_JOINT_OF, records)))):
                return plan
        columns: dict[int, int] = {}
        for record in records:
            for index in (record.parent_index, record.child_index):
                if index is not None and not bodies[index].fixed and (mobile is None or index in mobile):
                    columns.setdefault(index, len(columns))
        k = len(columns)
        order = np.array(sorted(columns, key=columns.__getitem__), dtype=int)
        parent = np.array([n if r.parent_index is None else r.parent_index for r in records], dtype=int)
        child = np.array([r.child_index for r in records], dtype=int)
        row_joint, direction, measure, special, rotation = [], [], [], [], []
        for j, record in enumerate(records):
            for kind, slot in _ROW_TEMPLATES[record.joint.type]:
                row_joint.append(j)
                direction.append(_DIRECTION_SLOT[kind](slot))
                measure.append(_MEASURE_SLOT[kind])
                special.append(kind == 2)
                rotation.append(kind <= 2)
        limit_joint, quantity, bound, sign, cylinder_plane = [], [], [], [], []
        for j, record in enumerate(records):
            joint = record.joint
            candidates = []
            if joint.translation_range_m is not None:
                low, high = joint.translation_range_m
                if joint.type in AXIAL_COORDINATE_TYPES:
                    candidates += [(_AXIAL, low, 1.0), (_AXIAL, high, -1.0)]
                if joint.type in PLANE_COORDINATE_TYPES:
                    candidates.append((_PLANE, high, -1.0))
                    if low > 0:
                        candidates.append((_PLANE, low, 1.0))
            if joint.rotation_range_rad is not None and joint.type in ("revolute", "cylindrical", "cylinder_plane"):
                low, high = joint.rotation_range_rad
                candidates += [(_ANGLE, low, 1.0), (_ANGLE, high, -1.0)]
            for q, b, s in candidates:
                if np.isfinite(b):
                    limit_joint.append(j)
                    quantity.append(q)
                    bound.append(b)
                    sign.append(s)
                    cylinder_plane.append(joint.type == "cylinder_plane")
                    rotation.append(q == _ANGLE)
        all_joints = np.array(row_joint + limit_joint, dtype=int)
        column_of = np.full(n + 1, k, dtype=int)  # k: the discarded column block
        for index, column in columns.items():
            column_of[index] = column
        offsets = np.arange(6)
        if len(all_joints):
            scatter_columns = np.hstack([6 * column_of[child[all_joints]][:, None] + offsets,
                                         6 * column_of[parent[all_joints]][:, None] + offsets])
        else:
            scatter_columns = np.zeros((0, 12), int)
        scatter_rows = np.repeat(np.arange(len(all_joints)), 12).reshape(-1, 12)
        plan = _Plan(
            list(records), [r.joint for r in records], frozen, columns, order, parent, child,
            np.array([r.anchor2parent for r in records]), np.array([r.anchor2child for r in records]),
            all_joints, np.array(direction, int), np.array(measure, int), np.array(special, bool), np.array(rotation, bool),
            np.array(limit_joint, int), np.array(quantity, int), np.array(bound, float), np.array(sign, float),
            np.array(cylinder_plane, bool), scatter_rows, scatter_columns,
            np.array([bodies[i].inverse_mass_per_kg for i in order], float).reshape(k),
            np.array([bodies[i].inverse_inertia_principal for i in order], float).reshape(k, 3), column_of)
        self._plans = [plan] + self._plans[:3]
        return plan

    def _rows(self, plan: _Plan, states: BodyStates) -> ProjectionRows:
        """Errors and Jacobian of the equality rows and of the limit rows within the margin."""
        if self._uses_kernel(plan):
            errors, jacobian, is_limit, is_rotation = projection_kernel.rows(
                states.rotations, states.positions, *plan.kernel_rows, len(plan.columns), self.limit_margin_m)
            return ProjectionRows(errors, jacobian, is_limit, is_rotation, plan.columns)
        rotations = np.concatenate([states.rotations, np.eye(3)[None]])
        positions = np.concatenate([states.positions, np.zeros((1, 3))])
        rotation_p = rotations[plan.parent] @ plan.anchor2parent[:, :3, :3]  # (J, 3, 3) parent anchor axes
        rotation_c = rotations[plan.child] @ plan.anchor2child[:, :3, :3]
        origin_p = np.einsum("jab,jb->ja", rotations[plan.parent], plan.anchor2parent[:, :3, 3]) + positions[plan.parent]
        origin_c = np.einsum("jab,jb->ja", rotations[plan.child], plan.anchor2child[:, :3, 3]) + positions[plan.child]
        offset = origin_c - origin_p
        axes_p = np.swapaxes(rotation_p, 1, 2)  # (J, 3 axes, 3)
        axes_c = np.swapaxes(rotation_c, 1, 2)
        z_p, x_c = axes_p[:, 2], axes_c[:, 0]
        vectors = np.empty((len(offset), 7, 3))  # the direction table: scene axes, parent axes, x_c x z_p
        vectors[:, :3] = _EYE3_ROWS
        vectors[:, 3:6] = axes_p
        vectors[:, 6] = cross3(x_c, z_p)
        measures = np.stack([_batched_rotation_vectors(rotation_c @ axes_p), cross3(z_p, axes_c[:, 2]), offset], axis=1)
        e = len(plan.row_direction)
        joints_e = plan.row_joint[:e]
        directions = vectors[joints_e, plan.row_direction]
        errors = np.einsum("ij,ij->i", directions, measures[joints_e, plan.row_measure])
        if plan.row_special.any():
            special = joints_e[plan.row_special]
            errors[plan.row_special] = np.einsum("ij,ij->i", x_c[special], z_p[special])
        is_rotation = plan.is_rotation
        keep = np.ones(len(plan.row_joint), bool)
        if len(plan.limit_joint):
            lj = plan.limit_joint
            zl, offl = z_p[lj], offset[lj]
            axial = np.einsum("ij,ij->i", zl, offl)
            in_plane = offl - axial[:, None] * zl
            radius = np.sqrt(np.einsum("ij,ij->i", in_plane, in_plane))
            cylinder = plan.limit_cylinder_plane
            xc, yc, zc = axes_c[lj, 0], axes_c[lj, 1], axes_c[lj, 2]
            xp, yp = axes_p[lj, 0], axes_p[lj, 1]
            angle = np.where(cylinder, np.arctan2(np.einsum("ij,ij->i", yc, zl), np.einsum("ij,ij->i", zc, zl)),
                             np.arctan2(np.einsum("ij,ij->i", yp, xc), np.einsum("ij,ij->i", xp, xc)))
            is_axial, is_plane = plan.limit_quantity == _AXIAL, plan.limit_quantity == _PLANE
            q = np.where(is_axial, axial, np.where(is_plane, radius, angle))
            limit_errors = plan.limit_sign * (q - plan.limit_bound)
            radial = in_plane / np.where(radius > 1e-12, radius, 1.0)[:, None]
            axis = np.where(cylinder[:, None], xc, zl)
            limit_directions = plan.limit_sign[:, None] * np.where(
                is_axial[:, None], zl, np.where(is_plane[:, None], radial, axis))
            active = (limit_errors <= self.limit_margin_m) & (~is_plane | (radius > 1e-12))
            keep[e:] = active
            directions = np.concatenate([directions, limit_directions])
            errors = np.concatenate([errors, limit_errors])
        row_joint = plan.row_joint
        origin = origin_c[row_joint]
        lever_c = origin - positions[plan.child[row_joint]]
        lever_p = origin - positions[plan.parent[row_joint]]
        rot = is_rotation[:, None]
        zero = np.zeros_like(directions)
        translation_part = np.where(rot, zero, directions)
        blocks = np.hstack([np.where(rot, directions, cross3(lever_c, directions)), translation_part,
                            -np.where(rot, directions, cross3(lever_p, directions)), -translation_part])
        k = len(plan.columns)
        jacobian = np.zeros((len(row_joint), 6 * (k + 1)))
        jacobian[plan.scatter_rows, plan.scatter_columns] = blocks
        is_limit = np.arange(len(row_joint)) >= e
        if not keep.all():
            errors, jacobian, is_limit, is_rotation = errors[keep], jacobian[keep], is_limit[keep], is_rotation[keep]
        return ProjectionRows(errors, jacobian[:, :6 * k], is_limit, is_rotation, plan.columns)

    @staticmethod
    def _weighted(plan: _Plan, states: BodyStates, jacobian: np.ndarray) -> np.ndarray:
        """M^-1 J^T (6k, m), block by block (no dense inverse mass)."""
        k = len(plan.order)
        rotations = states.rotations[plan.order]
        inverse_inertia = (rotations * plan.inverse_inertia_principal[:, None, :]) @ np.swapaxes(rotations, 1, 2)
        blocks = jacobian.reshape(len(jacobian), k, 6)
        weighted = np.empty_like(blocks)
        weighted[:, :, :3] = np.einsum("kab,mkb->mka", inverse_inertia, blocks[:, :, :3])
        weighted[:, :, 3:] = blocks[:, :, 3:] * plan.inverse_mass[None, :, None]
        return weighted.reshape(len(jacobian), 6 * k).T

    @staticmethod
    def _sparse_weighted(plan: _Plan, states: BodyStates, jacobian: np.ndarray):
        """M^-1 J^T (6k, m) and J (m, 6k) as sparse matrices (block-diagonal M^-1)."""
        k = len(plan.order)
        rotations = states.rotations[plan.order]
        blocks = np.zeros((k, 6, 6))
        blocks[:, :3, :3] = (rotations * plan.inverse_inertia_principal[:, None, :]) @ np.swapaxes(rotations, 1, 2)
        blocks[:, 3:, 3:] = plan.inverse_mass[:, None, None] * np.eye(3)
        inverse_mass = sparse.bsr_matrix((blocks, np.arange(k), np.arange(k + 1)), shape=(6 * k, 6 * k)).tocsr()
        jac = sparse.csr_matrix(jacobian)
        return (inverse_mass @ jac.T).tocsc(), jac

    def _solve(self, matrix, rhs: np.ndarray) -> np.ndarray:
        if sparse.issparse(matrix):
            diagonal = matrix.diagonal()
            scale = max(float(diagonal.mean()), 1e-30)
            regularized = (matrix + self.regularization * scale * sparse.identity(len(rhs), format="csc")).tocsc()
            return np.atleast_1d(spsolve(regularized, rhs))
        diagonal = np.diagonal(matrix)
        scale = max(float(diagonal.mean()), 1e-30)
        regularized = matrix.copy()
        regularized.flat[::len(rhs) + 1] += self.regularization * scale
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
        plan = self._plan(records, bodies, len(states.positions), mobile)
        if self._uses_kernel(plan):
            try:
                done, report.before_m, report.before_rad = projection_kernel.project(
                    states.rotations, states.positions, states.linear, states.angular, *plan.kernel_rows, plan.order,
                    plan.inverse_mass, plan.inverse_inertia_principal, self.limit_margin_m, float(timestep_s),
                    bool(velocities), self.regularization)
            except np.linalg.LinAlgError:
                done = projection_kernel.NOT_FINITE
            if done == projection_kernel.PROJECTED:
                return self._measured(report, plan, states, measure)
            if done != projection_kernel.NOT_FINITE:
                return report
            # Not finite (a diverging step) or singular: the numpy path, which carries NaN on to the
            # engine's guard (a rollback) and solves a singular system by least squares.
            report = ProjectionReport()
        rows = self._rows(plan, states)
        if rows.errors.size == 0:
            return report
        equality = ~rows.is_limit
        report.before_m = float(np.max(np.abs(rows.errors[equality & ~rows.is_rotation]), initial=0.0))
        report.before_rad = float(np.max(np.abs(rows.errors[equality & rows.is_rotation]), initial=0.0))
        if not plan.columns:
            return report
        order = plan.order
        # M^-1 J^T and J M^-1 J^T of all rows once (the velocity step does not move the bodies): subsets index them
        if len(rows.errors) > SPARSE_ROWS:
            weighted_all, jac_sparse = self._sparse_weighted(plan, states, rows.jacobian)
            matrix_all = (jac_sparse @ weighted_all).tocsr()

            def block(mask):
                return matrix_all[mask][:, mask]
        else:
            weighted_all = self._weighted(plan, states, rows.jacobian)
            matrix_all = rows.jacobian @ weighted_all

            def block(mask):
                return matrix_all[np.ix_(mask, mask)]
        if velocities:
            twist = np.hstack([states.angular[order], states.linear[order]]).reshape(-1)
            relative = rows.jacobian @ twist
            # one-sided limit rows: act only when the coordinate would leave the range this step
            positive_error = np.maximum(rows.errors, 0.0)
            active = equality | (relative * timestep_s + positive_error < 0.0)
            target = np.where(rows.is_limit, -positive_error / timestep_s, 0.0)
            correction = np.zeros_like(twist)
            for _ in range(2):
                if not np.any(active):
                    break
                weighted = weighted_all[:, active]
                impulse = self._solve(block(active), target[active] - relative[active])
                correction = weighted @ impulse
                pulling = rows.is_limit[active] & (impulse < 0)
                if not np.any(pulling):
                    break
                active[np.flatnonzero(active)[pulling]] = False
            twists = (twist + correction).reshape(-1, 6)
            states.angular[order] = twists[:, :3]
            states.linear[order] = twists[:, 3:]
        # positions: one Gauss-Newton step on the violated rows (equalities and crossed limits)
        violated = equality | (rows.errors < 0.0)
        if violated.all():
            weighted, matrix = weighted_all, matrix_all
        else:
            weighted, matrix = weighted_all[:, violated], block(violated)
        displacement = (weighted @ self._solve(matrix, -rows.errors[violated])).reshape(-1, 6)
        states.rotations[order] = _batched_rotation_matrices(displacement[:, :3]) @ states.rotations[order]
        states.positions[order] = states.positions[order] + displacement[:, 3:]
        return self._measured(report, plan, states, measure)

    def _measured(self, report: ProjectionReport, plan: _Plan, states: BodyStates, measure: bool) -> ProjectionReport:
        """``report`` with the errors after the projection (NaN without ``measure``)."""
        if not measure:
            report.after_m, report.after_rad = float("nan"), float("nan")
            return report
        after = self._rows(plan, states)
        report.after_m = float(np.max(np.abs(after.errors[~after.is_limit & ~after.is_rotation]), initial=0.0))
        report.after_rad = float(np.max(np.abs(after.errors[~after.is_limit & after.is_rotation]), initial=0.0))
        return report
