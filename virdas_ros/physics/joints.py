"""The two joint designs: (B) post-step projection in numpy, (A) chains of light PyBullet links.

Both start from a ``JointRecord``: the joint's anchor frame attached to the parent and to the
child (``virdas_ros.core.joint_motion``). Design B ("projection") lets PyBullet step the parts
freely and then removes, with one mass-weighted least-squares solve over all joints, the
constrained part of the velocities (an impulse) and of the positions (a displacement): the
post-stabilization of Cline and Pai. Design A ("chain") realizes each joint as a multibody of
light massless-ish links with native prismatic/revolute/spherical joints between two
JOINT_FIXED user constraints (to the parent and to the child), so PyBullet's own solver holds it.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field

import numpy as np
import pybullet
from scipy import sparse
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation

from virdas_ros.core.joint_motion import (
    AXIAL_COORDINATE_TYPES, PLANE_COORDINATE_TYPES, ROTATION_ROW_COUNT, JointDef, cross3, equality_rows,
    rotation_matrix, rotation_vector,
)
from virdas_ros.physics import projection_kernel
from virdas_ros.physics.bodies import Body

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

    def _uses_kernel(self, plan: _Plan) -> bool:
        return self.compiled and len(plan.row_joint) <= SPARSE_ROWS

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


# Design A: link sequences (joint type, axis in the anchor frame) per joint type.
_X, _Y, _Z = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
CHAIN_LINKS: dict[str, list[tuple[int, list[float]]]] = {
    "fixed": [],
    "revolute": [(pybullet.JOINT_REVOLUTE, _Z)],
    "prismatic": [(pybullet.JOINT_PRISMATIC, _Z)],
    "cylindrical": [(pybullet.JOINT_PRISMATIC, _Z), (pybullet.JOINT_REVOLUTE, _Z)],
    "spherical": [(pybullet.JOINT_SPHERICAL, _Z)],
    "planar": [(pybullet.JOINT_PRISMATIC, _X), (pybullet.JOINT_PRISMATIC, _Y), (pybullet.JOINT_REVOLUTE, _Z)],
    "cylinder_plane": [(pybullet.JOINT_PRISMATIC, _X), (pybullet.JOINT_PRISMATIC, _Y),
                       (pybullet.JOINT_REVOLUTE, _Z), (pybullet.JOINT_REVOLUTE, _X)],
    "sphere_plane": [(pybullet.JOINT_PRISMATIC, _X), (pybullet.JOINT_PRISMATIC, _Y), (pybullet.JOINT_SPHERICAL, _Z)],
}
# Which link carries the translation and the rotation range (None: not supported by the chain).
CHAIN_RANGE_LINKS: dict[str, tuple[int | None, int | None]] = {
    "revolute": (None, 0), "prismatic": (0, None), "cylindrical": (0, 1), "cylinder_plane": (None, 3),
}


def _quaternion(rotation: np.ndarray) -> list[float]:
    return Rotation.from_matrix(rotation).as_quat().tolist()


def chain_coordinates(joint_type: str, parent_anchor: np.ndarray, child_anchor: np.ndarray) -> list:
    """Joint positions of the chain links that put the last link on the child's anchor frame."""
    rotation_p = parent_anchor[:3, :3]
    offset = rotation_p.T @ (child_anchor[:3, 3] - parent_anchor[:3, 3])
    relative = rotation_p.T @ child_anchor[:3, :3]
    yaw = float(np.arctan2(relative[1, 0], relative[0, 0]))
    if joint_type == "revolute":
        return [yaw]
    if joint_type == "prismatic":
        return [offset[2]]
    if joint_type == "cylindrical":
        return [offset[2], yaw]
    if joint_type == "spherical":
        return [_quaternion(relative)]
    if joint_type == "planar":
        return [offset[0], offset[1], yaw]
    if joint_type == "cylinder_plane":
        remainder = rotation_matrix(np.array([0.0, 0.0, -yaw])) @ relative
        return [offset[0], offset[1], yaw, float(np.arctan2(remainder[2, 1], remainder[1, 1]))]
    if joint_type == "sphere_plane":
        return [offset[0], offset[1], _quaternion(relative)]
    return []


class ChainBuilder:
    """Design A: builds, re-synchronizes and removes chain multibodies."""

    def __init__(self, client: int, link_mass_ratio: float = 0.02, max_force_n: float = 1e4):
        self.client = client
        self.link_mass_ratio = link_mass_ratio
        self.max_force_n = max_force_n

    def build(self, record: JointRecord, states: BodyStates, bodies: list[Body]) -> ChainHandle:
        client = self.client
        joint_type = record.joint.type
        parent_anchor, child_anchor = joint_anchor_poses(record, states)
        child = bodies[record.child_index]
        parent = bodies[record.parent_index] if record.parent_index is not None else None
        links = CHAIN_LINKS[joint_type]
        constraint_ids: list[int] = []
        if not links:  # fixed: one user constraint, no chain
            # PyBullet fixes to the world only as the child (-1): then the part is the "parent" side
            first, first_frame, second, second_frame = (
                (parent.body_id, record.anchor2parent, child.body_id, record.anchor2child) if parent is not None
                else (child.body_id, record.anchor2child, -1, record.anchor2parent))
            constraint = pybullet.createConstraint(
                first, -1, second, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                parentFramePosition=first_frame[:3, 3].tolist(), childFramePosition=second_frame[:3, 3].tolist(),
                parentFrameOrientation=_quaternion(first_frame[:3, :3]),
                childFrameOrientation=_quaternion(second_frame[:3, :3]), physicsClientId=client)
            pybullet.changeConstraint(constraint, maxForce=self.max_force_n, physicsClientId=client)
            return ChainHandle(-1, [constraint], [])
        mass = max(self.link_mass_ratio * child.mass_kg, 1e-6)
        size = max(child.size_m, 1e-3)
        inertia = [mass * size * size / 6.0] * 3
        dynamic_parent = parent is not None and not parent.fixed
        chain_id = pybullet.createMultiBody(
            baseMass=mass if dynamic_parent else 0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1,
            basePosition=parent_anchor[:3, 3].tolist(), baseOrientation=_quaternion(parent_anchor[:3, :3]),
            linkMasses=[mass] * len(links), linkCollisionShapeIndices=[-1] * len(links),
            linkVisualShapeIndices=[-1] * len(links), linkPositions=[[0, 0, 0]] * len(links),
            linkOrientations=[[0, 0, 0, 1]] * len(links), linkInertialFramePositions=[[0, 0, 0]] * len(links),
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * len(links), linkParentIndices=list(range(len(links))),
            linkJointTypes=[t for t, _ in links], linkJointAxis=[a for _, a in links], physicsClientId=client)
        for link in range(-1, len(links)):
            if link >= 0 or dynamic_parent:
                pybullet.changeDynamics(chain_id, link, localInertiaDiagonal=inertia, linearDamping=0.0,
                                        angularDamping=0.0, jointDamping=0.0, physicsClientId=client)
        for link, (link_type, _) in enumerate(links):
            if link_type == pybullet.JOINT_SPHERICAL:
                pybullet.setJointMotorControlMultiDof(chain_id, link, pybullet.POSITION_CONTROL, targetPosition=[0, 0, 0, 1],
                                                      targetVelocity=[0, 0, 0], positionGain=0, velocityGain=0,
                                                      force=[0, 0, 0], physicsClientId=client)
            else:
                pybullet.setJointMotorControl2(chain_id, link, pybullet.VELOCITY_CONTROL, force=0, physicsClientId=client)
        translation_link, rotation_link = CHAIN_RANGE_LINKS.get(joint_type, (None, None))
        for range_link, bounds in ((translation_link, record.joint.translation_range_m),
                                   (rotation_link, record.joint.rotation_range_rad)):
            if range_link is not None and bounds is not None:
                lower, upper = (float(np.clip(b, -1e6, 1e6)) for b in bounds)  # PyBullet needs finite limits
                pybullet.changeDynamics(chain_id, range_link, jointLowerLimit=lower, jointUpperLimit=upper,
                                        jointLimitForce=self.max_force_n, physicsClientId=client)
        if parent is not None and dynamic_parent:
            constraint_ids.append(pybullet.createConstraint(
                parent.body_id, -1, chain_id, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                parentFramePosition=record.anchor2parent[:3, 3].tolist(), childFramePosition=[0, 0, 0],
                parentFrameOrientation=_quaternion(record.anchor2parent[:3, :3]), physicsClientId=client))
        constraint_ids.append(pybullet.createConstraint(
            chain_id, len(links) - 1, child.body_id, -1, pybullet.JOINT_FIXED, [0, 0, 0],
            parentFramePosition=[0, 0, 0], childFramePosition=record.anchor2child[:3, 3].tolist(),
            childFrameOrientation=_quaternion(record.anchor2child[:3, :3]), physicsClientId=client))
        for constraint in constraint_ids:
            pybullet.changeConstraint(constraint, maxForce=self.max_force_n, physicsClientId=client)
        handle = ChainHandle(chain_id, constraint_ids, [t for t, _ in links])
        self.sync(record, handle, states)
        return handle

    def sync(self, record: JointRecord, handle: ChainHandle, states: BodyStates) -> None:
        """Put the chain's base and links on the current parent and child poses and velocities."""
        if handle.body_id < 0:
            return
        client = self.client
        parent_anchor, child_anchor = joint_anchor_poses(record, states)
        pybullet.resetBasePositionAndOrientation(handle.body_id, parent_anchor[:3, 3].tolist(),
                                                 _quaternion(parent_anchor[:3, :3]), physicsClientId=client)
        origin = child_anchor[:3, 3]
        if record.parent_index is not None:
            p = record.parent_index
            parent_omega = states.angular[p]
            parent_velocity_at_anchor = states.linear[p] + cross3(parent_omega, parent_anchor[:3, 3] - states.positions[p])
            pybullet.resetBaseVelocity(handle.body_id, parent_velocity_at_anchor.tolist(), parent_omega.tolist(),
                                       physicsClientId=client)
            parent_velocity_at_origin = states.linear[p] + cross3(parent_omega, origin - states.positions[p])
        else:
            parent_omega = np.zeros(3)
            parent_velocity_at_origin = np.zeros(3)
        c = record.child_index
        omega_rel = parent_anchor[:3, :3].T @ (states.angular[c] - parent_omega)
        velocity_rel = parent_anchor[:3, :3].T @ (states.linear[c] + cross3(states.angular[c], origin - states.positions[c])
                                                  - parent_velocity_at_origin)
        coordinates = chain_coordinates(record.joint.type, parent_anchor, child_anchor)
        for link, (link_type, value) in enumerate(zip(handle.link_types, coordinates)):
            if link_type == pybullet.JOINT_SPHERICAL:
                relative = Rotation.from_quat(value).as_matrix()
                pybullet.resetJointStateMultiDof(handle.body_id, link, targetValue=list(value),
                                                 targetVelocity=(relative.T @ omega_rel).tolist(), physicsClientId=client)
                continue
            axis = np.array(CHAIN_LINKS[record.joint.type][link][1])
            speed = float(axis @ (velocity_rel if link_type == pybullet.JOINT_PRISMATIC else omega_rel))
            pybullet.resetJointState(handle.body_id, link, targetValue=float(value), targetVelocity=speed,
                                     physicsClientId=client)

    def remove(self, handle: ChainHandle) -> None:
        for constraint in handle.constraint_ids:
            pybullet.removeConstraint(constraint, physicsClientId=self.client)
        if handle.body_id >= 0:
            pybullet.removeBody(handle.body_id, physicsClientId=self.client)
