"""A reference integrator of the paper's kind: Newton-Euler rigid bodies, joints at acceleration level, RK4.

Pure numpy (no PyBullet, no rclpy). Each body has a mass [kg] and a full inertia tensor
(3, 3) [kg m^2] about its COM in its own *body frame* (any axes, origin at the COM). The state
holds, per body, the body frame's position (n, 3) [m] and quaternion (n, 4) xyzw in the scene
frame, and the linear (n, 3) [m/s] and angular (n, 3) [rad/s] velocities in the scene frame.

Equations (generalized velocity ``u = (v_1, w_1, ..., v_n, w_n)``)::

    m_i a_i = f_i                      (gravity and applied forces)
    I_i dw_i = tau_i - w_i x (I_i w_i)   (I_i in the scene frame: gyroscopic term)
    J du + b = -2 zeta omega_b J u - omega_b^2 phi      (every joint row, acceleration level)

``phi`` are position-level constraint functions of two kinds, built per joint type (Table 1):
a *point row* ``d . (p_c - p_p)`` (``d`` a direction fixed in the parent, ``p_c``/``p_p`` the
anchor origin attached to child/parent) and an *axis row* ``a . b`` (``a`` fixed in the parent,
``b`` in the child). Their ``b`` (the velocity-product terms of ``d^2 phi / dt^2``) holds the
paper's ``w x (w x c)`` terms: a spherical joint's rows are exactly
``a_i + dw_i x c_i + w_i x (w_i x c_i) = a_j + dw_j x c_j + w_j x (w_j x c_j)``. The multipliers
come from one dense solve of ``J M^-1 J^T``. Stabilization: Baumgarte (``omega_b`` a fraction of
``1/h``, critically damped) and, after each step, a mass-weighted projection of the velocities
and positions back onto the joints (which also enforces joint ranges, one-sided, as inelastic
stops). Integration: classical 4th-order Runge-Kutta; quaternions renormalized after each step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from virdas_ros.core.errors import InputError
from virdas_ros.core.joint_motion import REALIZABLE_JOINT_TYPES, limit_rows

STABILIZATIONS = ("projection", "baumgarte", "both", "none")
# A force law evaluated at every RK4 stage: (time [s], state) -> (forces (n, 3) [N], torques (n, 3) [N m]), scene frame.
ForceLaw = Callable[[float, "RigidState"], tuple[np.ndarray, np.ndarray]]

_X, _Y, _Z = np.eye(3)
# Per joint type: axis rows (anchor axis on the parent, anchor axis on the child) and point-row directions.
_AXIS_ROWS: dict[str, tuple[tuple[np.ndarray, np.ndarray], ...]] = {
    "fixed": ((_X, _Y), (_Y, _Z), (_Z, _X)),
    "revolute": ((_Z, _X), (_Z, _Y)),
    "prismatic": ((_X, _Y), (_Y, _Z), (_Z, _X)),
    "cylindrical": ((_Z, _X), (_Z, _Y)),
    "spherical": (),
    "planar": ((_Z, _X), (_Z, _Y)),
    "cylinder_plane": ((_Z, _X),),
    "sphere_plane": (),
}
_POINT_ROWS: dict[str, tuple[np.ndarray, ...]] = {
    "fixed": (_X, _Y, _Z), "revolute": (_X, _Y, _Z), "prismatic": (_X, _Y), "cylindrical": (_X, _Y),
    "spherical": (_X, _Y, _Z), "planar": (_Z,), "cylinder_plane": (_Z,), "sphere_plane": (_Z,),
}


def _array(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise InputError(f"{what}: expected shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{what}: non-finite values")
    return array


_P, _Q = [1, 2, 0], [2, 0, 1]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (k, 3) arrays (np.cross is slow on small arrays)."""
    return a.take(_P, axis=-1) * b.take(_Q, axis=-1) - a.take(_Q, axis=-1) * b.take(_P, axis=-1)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


# R (flattened, row-major) = sum_ij q_i q_j C[4i + j] / |q|^2 for q = (x, y, z, w): two calls for any n.
_QUATERNION_TO_MATRIX = np.zeros((16, 9))
for _entry, _terms in enumerate((
        ((0, 0, 1), (1, 1, -1), (2, 2, -1), (3, 3, 1)), ((0, 1, 2), (2, 3, -2)), ((0, 2, 2), (1, 3, 2)),
        ((0, 1, 2), (2, 3, 2)), ((0, 0, -1), (1, 1, 1), (2, 2, -1), (3, 3, 1)), ((1, 2, 2), (0, 3, -2)),
        ((0, 2, 2), (1, 3, -2)), ((1, 2, 2), (0, 3, 2)), ((0, 0, -1), (1, 1, -1), (2, 2, 1), (3, 3, 1)))):
    for _i, _j, _c in _terms:
        _QUATERNION_TO_MATRIX[4 * _i + _j, _entry] += _c


def rotations_from_quaternions(quaternions_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of quaternions (n, 4) xyzw (normalized on the way)."""
    q = np.asarray(quaternions_xyzw, dtype=float).reshape(-1, 4)
    outer = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)
    return ((outer @ _QUATERNION_TO_MATRIX) / outer[:, [0, 5, 10, 15]].sum(axis=1, keepdims=True)).reshape(-1, 3, 3)


def quaternion_rate(quaternions_xyzw: np.ndarray, angular_world_rad_s: np.ndarray) -> np.ndarray:
    """dq/dt (n, 4) for scene-frame angular velocities (n, 3): ``0.5 (w, 0) (x) q``."""
    q_vector, q_scalar = quaternions_xyzw[:, :3], quaternions_xyzw[:, 3:]
    rate = np.empty_like(quaternions_xyzw)
    rate[:, :3] = 0.5 * (q_scalar * angular_world_rad_s + _cross(angular_world_rad_s, q_vector))
    rate[:, 3] = -0.5 * _dot(angular_world_rad_s, q_vector)
    return rate


def rotate_quaternions(quaternions_xyzw: np.ndarray, rotation_vectors_rad: np.ndarray) -> np.ndarray:
    """``exp(theta) (x) q`` for scene-frame rotation vectors (n, 3) [rad]; renormalized."""
    angle = np.linalg.norm(rotation_vectors_rad, axis=1)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-300), 0.5)
    a_vector, a_scalar = rotation_vectors_rad * scale[:, None], np.cos(half)[:, None]
    b_vector, b_scalar = quaternions_xyzw[:, :3], quaternions_xyzw[:, 3:]
    out = np.empty_like(quaternions_xyzw)
    out[:, :3] = a_scalar * b_vector + b_scalar * a_vector + _cross(a_vector, b_vector)
    out[:, 3] = (a_scalar * b_scalar)[:, 0] - _dot(a_vector, b_vector)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


@dataclass(frozen=True)
class RigidBody:
    """A rigid body: ``mass_kg`` > 0 and ``inertia_body_kg_m2`` (3, 3), symmetric positive definite,
    about the COM in the body frame."""

    name: str
    mass_kg: float
    inertia_body_kg_m2: np.ndarray

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise InputError(f"body {self.name!r}: expected a positive finite mass, got {self.mass_kg!r}")
        inertia = _array(self.inertia_body_kg_m2, (3, 3), f"body {self.name!r} inertia")
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15) or np.min(np.linalg.eigvalsh(inertia)) <= 0:
            raise InputError(f"body {self.name!r}: the inertia tensor must be symmetric positive definite")
        object.__setattr__(self, "inertia_body_kg_m2", inertia)


@dataclass
class RigidState:
    """Positions (n, 3) [m], quaternions (n, 4) xyzw, linear (n, 3) [m/s] and angular (n, 3) [rad/s]
    velocities of the body frames, all in the scene frame."""

    positions_m: np.ndarray
    quaternions_xyzw: np.ndarray
    linear_m_s: np.ndarray
    angular_rad_s: np.ndarray

    @staticmethod
    def make(positions_m, quaternions_xyzw=None, linear_m_s=None, angular_rad_s=None) -> RigidState:
        """A checked state; omitted quaternions are identities and omitted velocities zero."""
        positions = np.atleast_2d(np.asarray(positions_m, dtype=float))
        n = len(positions)
        quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if quaternions_xyzw is None else quaternions_xyzw
        linear = np.zeros((n, 3)) if linear_m_s is None else linear_m_s
        angular = np.zeros((n, 3)) if angular_rad_s is None else angular_rad_s
        quaternions = _array(np.atleast_2d(quaternions), (n, 4), "quaternions_xyzw")
        norms = np.linalg.norm(quaternions, axis=1)
        if np.any(norms < 1e-9):
            raise InputError("quaternions_xyzw: zero quaternion")
        return RigidState(_array(positions, (n, 3), "positions_m"), quaternions / norms[:, None],
                          _array(np.atleast_2d(linear), (n, 3), "linear_m_s"),
                          _array(np.atleast_2d(angular), (n, 3), "angular_rad_s"))

    def copy(self) -> RigidState:
        return RigidState(self.positions_m.copy(), self.quaternions_xyzw.copy(), self.linear_m_s.copy(),
                          self.angular_rad_s.copy())

    @property
    def rotations(self) -> np.ndarray:
        """Body-to-scene rotation matrices (n, 3, 3)."""
        return rotations_from_quaternions(self.quaternions_xyzw)

    def pose(self, index: int | None) -> np.ndarray:
        """Body ``index``'s frame in the scene frame (4, 4); the identity for None (the world)."""
        pose = np.eye(4)
        if index is not None:
            pose[:3, :3] = rotations_from_quaternions(self.quaternions_xyzw[index:index + 1])[0]
            pose[:3, 3] = self.positions_m[index]
        return pose


@dataclass(frozen=True)
class JointConstraint:
    """A joint between body ``parent`` (None: the world, or any fixed part) and body ``child``.

    ``anchor2parent`` (4, 4): the anchor frame in the parent's body frame (the scene frame when the
    parent is None); ``anchor2child`` (4, 4) in the child's body frame. Anchor axes as in
    ``virdas_ros.core.joint_motion``. Ranges (lower, upper) or None, measured from formation.
    """

    type: str
    parent: int | None
    child: int
    anchor2parent: np.ndarray
    anchor2child: np.ndarray
    translation_range_m: tuple[float, float] | None = None
    rotation_range_rad: tuple[float, float] | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.type not in REALIZABLE_JOINT_TYPES:
            raise InputError(f"joint {self.name!r}: type {self.type!r}; expected one of {', '.join(REALIZABLE_JOINT_TYPES)}")
        if self.parent == self.child:
            raise InputError(f"joint {self.name!r}: parent and child are the same body {self.child}")
        object.__setattr__(self, "anchor2parent", _array(self.anchor2parent, (4, 4), f"joint {self.name!r} anchor2parent"))
        object.__setattr__(self, "anchor2child", _array(self.anchor2child, (4, 4), f"joint {self.name!r} anchor2child"))

    @property
    def has_ranges(self) -> bool:
        return self.translation_range_m is not None or self.rotation_range_rad is not None


def form_joint(joint_type: str, parent: int | None, child: int, anchor2world: np.ndarray, state: RigidState,
               name: str = "", translation_range_m=None, rotation_range_rad=None) -> JointConstraint:
    """A joint formed at the bodies' current poses with its anchor frame ``anchor2world`` (4, 4)."""
    anchor2world = _array(anchor2world, (4, 4), f"joint {name!r} anchor2world")
    return JointConstraint(joint_type, parent, child, np.linalg.inv(state.pose(parent)) @ anchor2world,
                           np.linalg.inv(state.pose(child)) @ anchor2world, translation_range_m, rotation_range_rad, name)


@dataclass
class _Rows:
    """The joint rows at one state: position errors ``phi`` (m,), velocity Jacobian (m, 6n) in
    u order (v, w) per body, and the velocity-product term ``bias`` (m,) of d^2 phi / dt^2."""

    phi: np.ndarray
    jacobian: np.ndarray
    bias: np.ndarray


@dataclass
class StepStats:
    """Largest joint violation after the last step: translation [m], rotation [rad]."""

    error_m: float = 0.0
    error_rad: float = 0.0


class ReferenceIntegrator:
    """Rigid bodies with joints, acceleration-level constraints, RK4 (module docstring).

    Args:
        bodies: the moving bodies; fixed parts are not bodies (joints to them have parent None).
        joints: the joints (``JointConstraint``), changeable later through ``joints``.
        gravity_m_s2: (3,) [m/s^2], scene frame.
        stabilization: "both" (Baumgarte and post-step projection, the default), "projection",
            "baumgarte" or "none".
        baumgarte_fraction: Baumgarte natural frequency as a fraction of 1/h (critically damped).
        projection_iterations: Gauss-Newton iterations of the position projection (stops early
            below ``projection_tolerance`` [m or rad]); one suffices when Baumgarte keeps the
            violation small (the error left is second order in it).
    """

    def __init__(self, bodies: Sequence[RigidBody], joints: Sequence[JointConstraint] = (), *,
                 gravity_m_s2=(0.0, 0.0, -9.81), stabilization: str = "both", baumgarte_fraction: float = 0.1,
                 projection_iterations: int = 1, projection_tolerance: float = 1e-11, limit_margin: float = 1e-4,
                 regularization: float = 1e-12):
        if stabilization not in STABILIZATIONS:
            raise InputError(f"stabilization {stabilization!r}: expected one of {', '.join(STABILIZATIONS)}")
        self.bodies = tuple(bodies)
        if not self.bodies:
            raise InputError("ReferenceIntegrator: expected at least one body")
        self.gravity_m_s2 = _array(gravity_m_s2, (3,), "gravity_m_s2")
        self.stabilization = stabilization
        self.baumgarte_fraction = float(baumgarte_fraction)
        self.projection_iterations = int(projection_iterations)
        self.projection_tolerance = float(projection_tolerance)
        self.limit_margin = float(limit_margin)
        self.regularization = float(regularization)
        self.masses = np.array([b.mass_kg for b in self.bodies])
        self.inertias_body = np.array([b.inertia_body_kg_m2 for b in self.bodies])
        self.inverse_inertias_body = np.linalg.inv(self.inertias_body)
        self.stats = StepStats()
        self.joints = list(joints)

    # --- joints -------------------------------------------------------------------------------
    @property
    def joints(self) -> list[JointConstraint]:
        return list(self._joints)

    @joints.setter
    def joints(self, joints: Sequence[JointConstraint]) -> None:
        n = len(self.bodies)
        for joint in joints:
            for index in (joint.parent, joint.child):
                if index is not None and not (0 <= index < n):
                    raise InputError(f"joint {joint.name!r}: body index {index} out of range 0..{n - 1}")
        self._joints = list(joints)
        axis_parent, axis_child, axis_a, axis_b = [], [], [], []
        point_parent, point_child, point_d, point_rp, point_rc = [], [], [], [], []
        static = n  # index of the padded identity "body" standing for the world
        for joint in self._joints:
            parent = static if joint.parent is None else joint.parent
            rotation_p, rotation_c = joint.anchor2parent[:3, :3], joint.anchor2child[:3, :3]
            for a, b in _AXIS_ROWS[joint.type]:
                axis_parent.append(parent)
                axis_child.append(joint.child)
                axis_a.append(rotation_p @ a)
                axis_b.append(rotation_c @ b)
            for d in _POINT_ROWS[joint.type]:
                point_parent.append(parent)
                point_child.append(joint.child)
                point_d.append(rotation_p @ d)
                point_rp.append(joint.anchor2parent[:3, 3])
                point_rc.append(joint.anchor2child[:3, 3])
        as_array = lambda values: np.array(values, dtype=float).reshape(-1, 3)  # noqa: E731
        k_axis, k_point = len(axis_parent), len(point_parent)
        self._axis_count, self._row_count = k_axis, k_axis + k_point
        axis_parent_ids, axis_child_ids = np.array(axis_parent, int), np.array(axis_child, int)
        point_parent_ids, point_child_ids = np.array(point_parent, int), np.array(point_child, int)
        # every local vector rotated by its body in one call: a (parent), b (child), d (parent), r_p, r_c
        self._local_owner = np.concatenate([axis_parent_ids, axis_child_ids, point_parent_ids, point_parent_ids, point_child_ids])
        self._local_vectors = np.vstack([as_array(axis_a), as_array(axis_b), as_array(point_d), as_array(point_rp),
                                         as_array(point_rc)])
        self._axis_bodies = (axis_parent_ids, axis_child_ids)
        self._point_bodies = (point_parent_ids, point_child_ids)
        # Jacobian scatter: per row (child v, child w, parent v, parent w) columns in the padded matrix
        children = np.concatenate([axis_child_ids, point_child_ids])
        parents = np.concatenate([axis_parent_ids, point_parent_ids])
        offsets = np.arange(6)
        self._jacobian_columns = np.hstack([6 * children[:, None] + offsets, 6 * parents[:, None] + offsets])
        self._jacobian_rows = np.repeat(np.arange(self._row_count), 12).reshape(-1, 12)
        self._ranged = [joint for joint in self._joints if joint.has_ranges]

    # --- mechanics ------------------------------------------------------------------------------
    def world_inertias(self, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scene-frame inertia tensors and their inverses, (n, 3, 3) each."""
        inertia = rotations @ self.inertias_body @ np.swapaxes(rotations, 1, 2)
        inverse = rotations @ self.inverse_inertias_body @ np.swapaxes(rotations, 1, 2)
        return inertia, inverse

    def energy(self, state: RigidState) -> float:
        """Kinetic plus gravitational potential energy [J]."""
        inertia, _ = self.world_inertias(state.rotations)
        spin = np.einsum("ni,nij,nj->", state.angular_rad_s, inertia, state.angular_rad_s)
        kinetic = 0.5 * float(np.sum(self.masses * _dot(state.linear_m_s, state.linear_m_s)) + spin)
        potential = -float(np.sum(self.masses * (state.positions_m @ self.gravity_m_s2)))
        return kinetic + potential

    def momentum(self, state: RigidState) -> tuple[np.ndarray, np.ndarray]:
        """Total linear momentum (3,) [kg m/s] and angular momentum about the scene origin (3,) [kg m^2/s]."""
        inertia, _ = self.world_inertias(state.rotations)
        linear = self.masses[:, None] * state.linear_m_s
        angular = np.einsum("nij,nj->ni", inertia, state.angular_rad_s) + _cross(state.positions_m, linear)
        return linear.sum(axis=0), angular.sum(axis=0)

    def _padded(self, state: RigidState, rotations: np.ndarray):
        n = len(self.bodies)
        positions = np.vstack([state.positions_m, np.zeros((1, 3))])
        rots = np.concatenate([rotations, np.eye(3)[None]], axis=0)
        linear = np.vstack([state.linear_m_s, np.zeros((1, 3))])
        angular = np.vstack([state.angular_rad_s, np.zeros((1, 3))])
        return n, positions, rots, linear, angular

    def rows(self, state: RigidState, rotations: np.ndarray | None = None) -> _Rows:
        """The joint rows (errors, Jacobian, velocity-product terms) at ``state``."""
        rotations = state.rotations if rotations is None else rotations
        n, positions, rots, linear, angular = self._padded(state, rotations)
        m, k = self._row_count, self._axis_count
        p = m - k
        if m == 0:
            return _Rows(np.zeros(0), np.zeros((0, 6 * n)), np.zeros(0))
        vectors = np.einsum("kij,kj->ki", rots[self._local_owner], self._local_vectors)
        a, b = vectors[:k], vectors[k:2 * k]
        d, lever_p, lever_c = vectors[2 * k:2 * k + p], vectors[2 * k + p:2 * k + 2 * p], vectors[2 * k + 2 * p:]
        axis_parent, axis_child = self._axis_bodies
        point_parent, point_child = self._point_bodies
        wp_a, wc_a = angular[axis_parent], angular[axis_child]
        wp_p, wc_p = angular[point_parent], angular[point_child]
        point_c = positions[point_child] + lever_c
        arm_p = point_c - positions[point_parent]
        # first-level products: a x b, w_p x a, w_c x b, w_c x c_c, w_p x c_p, c_c x d, arm_p x d, w_p x d
        first = _cross(np.vstack([a, wp_a, wc_a, wc_p, wp_p, lever_c, arm_p, wp_p]),
                       np.vstack([b, a, b, lever_c, lever_p, d, d, d]))
        axb, a_dot, b_dot = first[:k], first[k:2 * k], first[2 * k:3 * k]
        q = 3 * k
        wc_lc, wp_lp, lc_d, armp_d, d_dot = (first[q + i * p:q + (i + 1) * p] for i in range(5))
        second = _cross(np.vstack([wp_a, wc_a, wc_p, wp_p, wp_p]), np.vstack([a_dot, b_dot, wc_lc, wp_lp, d_dot]))
        wp_a_dot, wc_b_dot = second[:k], second[k:2 * k]
        centripetal = second[2 * k:2 * k + p] - second[2 * k + p:2 * k + 2 * p]
        wp_d_dot = second[2 * k + 2 * p:]
        gap = point_c - positions[point_parent] - lever_p
        gap_rate = linear[point_child] + wc_lc - linear[point_parent] - wp_lp
        phi = np.concatenate([_dot(a, b), _dot(d, gap)])
        bias = np.concatenate([_dot(wp_a_dot, b) + 2.0 * _dot(a_dot, b_dot) + _dot(a, wc_b_dot),
                               _dot(wp_d_dot, gap) + 2.0 * _dot(d_dot, gap_rate) + _dot(d, centripetal)])
        zeros = np.zeros((k, 3))
        blocks = np.vstack([np.hstack([zeros, -axb, zeros, axb]), np.hstack([d, lc_d, -d, -armp_d])])
        jacobian = np.zeros((m, 6 * (n + 1)))
        jacobian[self._jacobian_rows, self._jacobian_columns] = blocks
        return _Rows(phi, jacobian[:, :6 * n], bias)

    def row_kinds(self) -> np.ndarray:
        """(m,) bool: True for rotation rows [rad], False for translation rows [m]."""
        return np.arange(self._row_count) < self._axis_count

    def _inverse_mass_times(self, matrix: np.ndarray, inverse_inertia: np.ndarray) -> np.ndarray:
        """M^-1 @ matrix for matrix (6n, k)."""
        n = len(self.bodies)
        blocks = matrix.reshape(n, 6, -1)
        out = np.empty_like(blocks)
        out[:, :3] = blocks[:, :3] / self.masses[:, None, None]
        out[:, 3:] = inverse_inertia @ blocks[:, 3:]
        return out.reshape(6 * n, -1)

    def _solve(self, matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        scale = max(float(np.mean(np.diag(matrix))), 1e-30) if len(rhs) else 1.0
        regularized = matrix + self.regularization * scale * np.eye(len(rhs))
        try:
            return np.linalg.solve(regularized, rhs)
        except np.linalg.LinAlgError:
            return np.linalg.lstsq(regularized, rhs, rcond=None)[0]

    def accelerations(self, state: RigidState, forces_n: np.ndarray, torques_nm: np.ndarray,
                      baumgarte_rad_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear (n, 3) [m/s^2] and angular (n, 3) [rad/s^2] accelerations and the joint multipliers (m,)."""
        rotations = state.rotations
        inertia, inverse_inertia = self.world_inertias(rotations)
        angular = state.angular_rad_s
        gyroscopic = _cross(angular, np.einsum("nij,nj->ni", inertia, angular))
        linear_acc = self.gravity_m_s2 + forces_n / self.masses[:, None]
        angular_acc = np.einsum("nij,nj->ni", inverse_inertia, torques_nm - gyroscopic)
        if self._row_count == 0:
            return linear_acc, angular_acc, np.zeros(0)
        rows = self.rows(state, rotations)
        u = np.hstack([state.linear_m_s, angular]).reshape(-1)
        u_dot = np.hstack([linear_acc, angular_acc]).reshape(-1)
        jac = rows.jacobian
        weighted = self._inverse_mass_times(jac.T, inverse_inertia)
        rhs = -(jac @ u_dot + rows.bias)
        if baumgarte_rad_s > 0.0:
            rhs -= 2.0 * baumgarte_rad_s * (jac @ u) + baumgarte_rad_s ** 2 * rows.phi
        multipliers = self._solve(jac @ weighted, rhs)
        u_dot = (u_dot + weighted @ multipliers).reshape(-1, 6)
        return u_dot[:, :3], u_dot[:, 3:], multipliers

    def derivative(self, time_s: float, state: RigidState, forces_n, torques_nm, force_law: ForceLaw | None,
                   baumgarte_rad_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        forces, torques = forces_n, torques_nm
        if force_law is not None:
            extra_f, extra_t = force_law(time_s, state)
            forces, torques = forces + extra_f, torques + extra_t
        linear_acc, angular_acc, _ = self.accelerations(state, forces, torques, baumgarte_rad_s)
        return (state.linear_m_s, quaternion_rate(state.quaternions_xyzw, state.angular_rad_s), linear_acc, angular_acc)

    def step(self, state: RigidState, timestep_s: float, *, time_s: float = 0.0, forces_n=None, torques_nm=None,
             force_law: ForceLaw | None = None) -> RigidState:
        """One RK4 step of ``timestep_s`` [s] from ``state`` (not modified); returns the new state.

        ``forces_n``/``torques_nm`` (n, 3), scene frame, at the COMs, are held over the step;
        ``force_law`` is evaluated at every stage (springs, dampers).
        """
        h = float(timestep_s)
        if not (np.isfinite(h) and h > 0):
            raise InputError(f"timestep_s: expected a positive finite step, got {timestep_s!r}")
        n = len(self.bodies)
        forces = np.zeros((n, 3)) if forces_n is None else _array(forces_n, (n, 3), "forces_n")
        torques = np.zeros((n, 3)) if torques_nm is None else _array(torques_nm, (n, 3), "torques_nm")
        baumgarte = self.baumgarte_fraction / h if self.stabilization in ("baumgarte", "both") else 0.0

        def shifted(k, scale: float) -> RigidState:
            return RigidState(state.positions_m + scale * k[0], state.quaternions_xyzw + scale * k[1],
                              state.linear_m_s + scale * k[2], state.angular_rad_s + scale * k[3])

        k1 = self.derivative(time_s, state, forces, torques, force_law, baumgarte)
        k2 = self.derivative(time_s + 0.5 * h, shifted(k1, 0.5 * h), forces, torques, force_law, baumgarte)
        k3 = self.derivative(time_s + 0.5 * h, shifted(k2, 0.5 * h), forces, torques, force_law, baumgarte)
        k4 = self.derivative(time_s + h, shifted(k3, h), forces, torques, force_law, baumgarte)
        parts = [state.positions_m, state.quaternions_xyzw, state.linear_m_s, state.angular_rad_s]
        new = [p + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d) for p, a, b, c, d in zip(parts, k1, k2, k3, k4)]
        new[1] = new[1] / np.linalg.norm(new[1], axis=1, keepdims=True)
        result = RigidState(*new)
        if self.stabilization in ("projection", "both"):
            self.project(result, h)
        else:
            self.stats = self.errors(result)
        return result

    # --- stabilization -----------------------------------------------------------------------
    def _limit_rows(self, state: RigidState) -> tuple[np.ndarray, np.ndarray]:
        """Errors (k,) and body Jacobian rows (k, 6n) of the joint range limits within the margin."""
        n = len(self.bodies)
        errors, rows = [], []
        for joint in self._ranged:
            parent_anchor = state.pose(joint.parent) @ joint.anchor2parent
            child_anchor = state.pose(joint.child) @ joint.anchor2child
            limit_errors, relative_rows = limit_rows(joint, parent_anchor, child_anchor, self.limit_margin)
            if not len(limit_errors):
                continue
            origin = child_anchor[:3, 3]
            block = np.zeros((len(limit_errors), 6 * n))
            for index, sign in ((joint.child, 1.0), (joint.parent, -1.0)):
                if index is None:
                    continue
                lever = origin - state.positions_m[index]
                block[:, 6 * index:6 * index + 3] = sign * relative_rows[:, 3:]
                block[:, 6 * index + 3:6 * index + 6] = sign * (relative_rows[:, :3] + _cross(lever, relative_rows[:, 3:]))
            errors.append(limit_errors)
            rows.append(block)
        if not rows:
            return np.zeros(0), np.zeros((0, 6 * n))
        return np.concatenate(errors), np.vstack(rows)

    def project(self, state: RigidState, timestep_s: float) -> StepStats:
        """Project ``state`` (in place) onto the joints: velocities (equalities and one-sided range
        stops, inelastic), then positions (Gauss-Newton, mass-weighted). Returns the errors after."""
        if not self._joints:
            self.stats = StepStats()
            return self.stats
        rows = self.rows(state)
        limit_errors, limit_jac = self._limit_rows(state)
        jac = np.vstack([rows.jacobian, limit_jac])
        errors = np.concatenate([rows.phi, limit_errors])
        is_limit = np.concatenate([np.zeros(len(rows.phi), bool), np.ones(len(limit_errors), bool)])
        _, inverse_inertia = self.world_inertias(state.rotations)
        u = np.hstack([state.linear_m_s, state.angular_rad_s]).reshape(-1)
        relative = jac @ u
        positive = np.maximum(errors, 0.0)
        active = ~is_limit | (relative * timestep_s + positive < 0.0)
        target = np.where(is_limit, -positive / timestep_s, 0.0)
        correction = np.zeros_like(u)
        for _ in range(3):
            if not np.any(active):
                break
            sub = jac[active]
            weighted = self._inverse_mass_times(sub.T, inverse_inertia)
            impulse = self._solve(sub @ weighted, target[active] - relative[active])
            pulling = is_limit[active] & (impulse < 0.0)
            correction = weighted @ impulse
            if not np.any(pulling):
                break
            active[np.flatnonzero(active)[pulling]] = False
        twists = (u + correction).reshape(-1, 6)
        state.linear_m_s[:] = twists[:, :3]
        state.angular_rad_s[:] = twists[:, 3:]
        for iteration in range(max(self.projection_iterations, 1)):
            if iteration:
                rows = self.rows(state)
                limit_errors, limit_jac = self._limit_rows(state)
                jac = np.vstack([rows.jacobian, limit_jac])
                errors = np.concatenate([rows.phi, limit_errors])
                is_limit = np.concatenate([np.zeros(len(rows.phi), bool), np.ones(len(limit_errors), bool)])
            violated = ~is_limit | (errors < 0.0)
            if np.max(np.abs(errors[violated]), initial=0.0) <= self.projection_tolerance:
                break
            sub = jac[violated]
            _, inverse_inertia = self.world_inertias(state.rotations)
            weighted = self._inverse_mass_times(sub.T, inverse_inertia)
            displacement = (weighted @ self._solve(sub @ weighted, -errors[violated])).reshape(-1, 6)
            state.positions_m += displacement[:, :3]
            state.quaternions_xyzw[:] = rotate_quaternions(state.quaternions_xyzw, displacement[:, 3:])
        self.stats = self._stats(rows.phi)  # before the last correction: an upper bound on what is left
        return self.stats

    def _stats(self, phi: np.ndarray) -> StepStats:
        kinds = self.row_kinds()
        return StepStats(float(np.max(np.abs(phi[~kinds]), initial=0.0)),
                         float(np.max(np.abs(np.arcsin(np.clip(phi[kinds], -1, 1))), initial=0.0)))

    def errors(self, state: RigidState) -> StepStats:
        """Largest joint violation at ``state``: translation [m] and rotation [rad] (axis rows as angles)."""
        if not self._row_count:
            return StepStats()
        return self._stats(self.rows(state).phi)


def simulate(integrator: ReferenceIntegrator, state: RigidState, timestep_s: float, steps: int, *,
             force_law: ForceLaw | None = None, record: Callable[[float, RigidState], None] | None = None) -> RigidState:
    """Run ``steps`` steps from ``state`` (calling ``record(t, state)`` before the first and after each)."""
    time_s = 0.0
    if record is not None:
        record(time_s, state)
    for k in range(steps):
        state = integrator.step(state, timestep_s, time_s=time_s, force_law=force_law)
        time_s = (k + 1) * timestep_s
        if record is not None:
            record(time_s, state)
    return state


__all__ = (
    "ForceLaw", "JointConstraint", "ReferenceIntegrator", "RigidBody", "RigidState", "STABILIZATIONS", "StepStats",
    "form_joint", "quaternion_rate", "rotate_quaternions", "rotations_from_quaternions", "simulate",
)
