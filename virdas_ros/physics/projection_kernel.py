"""The batched joint projection compiled with numba: the same rows and solve as
``ProjectionSolver``'s numpy path, in loops over joints and rows.

The numpy path evaluates all joints at once, but on a scene like the mechanism (8 joints, about
30 rows) its ~150 array operations on tiny arrays cost half a physics step in call overhead alone
(bench/report.md, "Profile of a projection-design step"). Here the same arithmetic runs as one
compiled function per evaluation. Compiled once per machine (``cache=True`` keeps the machine
code next to this file, or in numba's user cache when that is read-only).

Arguments are the arrays of ``joints._Plan`` and ``joints.BodyStates``; see there for their
meaning. Rotations and positions come padded with one extra body, the world (identity, origin),
that joints to the world or to a fixed part use as parent.
"""

from __future__ import annotations

import numpy as np
from numba import njit

AXIAL, PLANE, ANGLE = 0, 1, 2  # the quantity a limit bounds (joints._AXIAL, ... are these)


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _rotation_vector(relative):
    """As ``joint_motion.rotation_vector`` (and ``joints._batched_rotation_vectors``)."""
    trace = relative[0, 0] + relative[1, 1] + relative[2, 2]
    angle = np.arccos(min(max((trace - 1.0) * 0.5, -1.0), 1.0))
    skew = np.array([relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1]])
    if angle < 1e-6:
        return 0.5 * skew
    if np.pi - angle < 1e-4:  # near a half turn: the axis from the symmetric part
        axis = np.empty(3)
        for a in range(3):
            axis[a] = np.sqrt(max((relative[a, a] + 1.0) * 0.5, 0.0))
        index = np.argmax(axis)
        for a in range(3):
            if a != index:
                sign = np.sign(relative[index, a] + relative[a, index])
                if sign != 0.0:
                    axis[a] *= sign
        return angle * axis / np.linalg.norm(axis)
    return angle / (2.0 * np.sin(angle)) * skew


@njit(cache=True)
def _rotation_matrix(vector):
    """As ``joints._batched_rotation_matrices`` for one vector (Rodrigues)."""
    angle = np.sqrt(vector[0] ** 2 + vector[1] ** 2 + vector[2] ** 2)
    result = np.eye(3)
    if angle < 1e-12:
        return result
    x, y, z = vector[0] / angle, vector[1] / angle, vector[2] / angle
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return result + np.sin(angle) * skew + (1.0 - np.cos(angle)) * (skew @ skew)


@njit(cache=True)
def rows(rotations, positions, parent, child, parent_rotation, parent_offset, child_rotation, child_offset, row_joint,
         row_direction, row_measure, row_special, is_rotation, limit_joint, limit_quantity, limit_bound, limit_sign,
         limit_cylinder_plane, column_of, k, limit_margin_m):
    """Errors (m,), Jacobian (m, 6k), is_limit (m,), is_rotation (m,) of the equality rows and of
    the limit rows within ``limit_margin_m``, as ``ProjectionSolver._rows`` computes them."""
    joints = parent.shape[0]
    e = row_direction.shape[0]
    candidates = row_joint.shape[0]
    vectors = np.zeros((joints, 7, 3))  # scene axes, parent anchor axes, x_c x z_p
    measures = np.zeros((joints, 3, 3))  # relative rotation vector, z_p x z_c, anchor offset
    origin_c = np.zeros((joints, 3))
    axes_c = np.zeros((joints, 3, 3))
    for j in range(joints):
        rotation_p = rotations[parent[j]] @ parent_rotation[j]
        rotation_c = rotations[child[j]] @ child_rotation[j]
        origin_p = rotations[parent[j]] @ parent_offset[j] + positions[parent[j]]
        origin_c[j] = rotations[child[j]] @ child_offset[j] + positions[child[j]]
        for a in range(3):
            vectors[j, a, a] = 1.0
            vectors[j, 3 + a] = rotation_p[:, a]
            axes_c[j, a] = rotation_c[:, a]
        vectors[j, 6] = _cross(axes_c[j, 0], vectors[j, 5])
        measures[j, 0] = _rotation_vector(rotation_c @ np.ascontiguousarray(rotation_p.T))
        measures[j, 1] = _cross(vectors[j, 5], axes_c[j, 2])
        measures[j, 2] = origin_c[j] - origin_p
    errors = np.empty(candidates)
    directions = np.empty((candidates, 3))
    keep = np.ones(candidates, dtype=np.bool_)
    for i in range(e):
        j = row_joint[i]
        directions[i] = vectors[j, row_direction[i]]
        if row_special[i]:
            errors[i] = axes_c[j, 0] @ vectors[j, 5]
        else:
            errors[i] = directions[i] @ measures[j, row_measure[i]]
    for n in range(candidates - e):
        j = limit_joint[n]
        z_p, offset = vectors[j, 5], measures[j, 2]
        axial = z_p @ offset
        in_plane = offset - axial * z_p
        radius = np.sqrt(in_plane @ in_plane)
        x_c, y_c, z_c = axes_c[j, 0], axes_c[j, 1], axes_c[j, 2]
        if limit_cylinder_plane[n]:
            angle = np.arctan2(y_c @ z_p, z_c @ z_p)
            axis = x_c
        else:
            angle = np.arctan2(vectors[j, 4] @ x_c, vectors[j, 3] @ x_c)
            axis = z_p
        quantity = limit_quantity[n]
        if quantity == AXIAL:
            value, direction = axial, z_p
        elif quantity == PLANE:
            value, direction = radius, in_plane / (radius if radius > 1e-12 else 1.0)
        else:
            value, direction = angle, axis
        errors[e + n] = limit_sign[n] * (value - limit_bound[n])
        directions[e + n] = limit_sign[n] * direction
        keep[e + n] = errors[e + n] <= limit_margin_m and (quantity != PLANE or radius > 1e-12)
    m = 0
    for i in range(candidates):
        if keep[i]:
            m += 1
    out_errors = np.empty(m)
    jacobian = np.zeros((m, 6 * k))
    out_limit = np.empty(m, dtype=np.bool_)
    out_rotation = np.empty(m, dtype=np.bool_)
    r = 0
    for i in range(candidates):
        if not keep[i]:
            continue
        j = row_joint[i]
        d = directions[i]
        out_errors[r] = errors[i]
        out_limit[r] = i >= e
        out_rotation[r] = is_rotation[i]
        for body, sign in ((child[j], 1.0), (parent[j], -1.0)):
            column = column_of[body]
            if column >= k:  # the world, a fixed part, or a part held still
                continue
            if is_rotation[i]:
                jacobian[r, 6 * column:6 * column + 3] = sign * d
            else:
                jacobian[r, 6 * column:6 * column + 3] = sign * _cross(origin_c[j] - positions[body], d)
                jacobian[r, 6 * column + 3:6 * column + 6] = sign * d
        r += 1
    return out_errors, jacobian, out_limit, out_rotation


@njit(cache=True)
def _solve(matrix, rhs, regularization):
    """As ``ProjectionSolver._solve`` (dense): Tikhonov-regularized relative to the mean diagonal."""
    n = rhs.shape[0]
    scale = 0.0
    for i in range(n):
        scale += matrix[i, i]
    scale = max(scale / n, 1e-30)
    regularized = matrix.copy()
    for i in range(n):
        regularized[i, i] += regularization * scale
    # Singular despite the regularization, or not finite (an overflow): numba raises
    # np.linalg.LinAlgError, and ProjectionSolver falls back to its numpy path.
    return np.linalg.solve(regularized, rhs)


@njit(cache=True)
def _subset(matrix, index):
    out = np.empty((index.shape[0], index.shape[0]))
    for a in range(index.shape[0]):
        for b in range(index.shape[0]):
            out[a, b] = matrix[index[a], index[b]]
    return out


@njit(cache=True)
def project(errors, jacobian, is_limit, order, rotations, positions, linear, angular, inverse_mass,
            inverse_inertia_principal, timestep_s, velocities, regularization):
    """Project the bodies ``order`` (rotations, positions, velocities: modified in place) onto the
    rows: the velocity impulse with one-sided limit rows (two active-set passes), then one
    Gauss-Newton position step on the violated rows, as ``ProjectionSolver.project``.

    Returns False, and changes nothing, when an input is not finite (a diverging step: the
    numpy path carries the NaN on to the engine's guard). Nothing is written either when a solve
    raises; the states are written only once both solves are done."""
    m = errors.shape[0]
    k = order.shape[0]
    if not (np.isfinite(errors).all() and np.isfinite(jacobian).all()):
        return False
    for c in range(k):
        body = order[c]
        if not (np.isfinite(rotations[body]).all() and np.isfinite(linear[body]).all()
                and np.isfinite(angular[body]).all()):
            return False
    weighted = np.empty((6 * k, m))  # M^-1 J^T, block by block
    for c in range(k):
        rotation = rotations[order[c]]
        inverse_inertia = (rotation * inverse_inertia_principal[c]) @ rotation.T
        weighted[6 * c:6 * c + 3] = inverse_inertia @ np.ascontiguousarray(jacobian[:, 6 * c:6 * c + 3].T)
        weighted[6 * c + 3:6 * c + 6] = inverse_mass[c] * jacobian[:, 6 * c + 3:6 * c + 6].T
    matrix = jacobian @ weighted
    equality = ~is_limit
    twist = np.empty(6 * k)
    correction = np.zeros(6 * k)
    if velocities:
        for c in range(k):
            twist[6 * c:6 * c + 3] = angular[order[c]]
            twist[6 * c + 3:6 * c + 6] = linear[order[c]]
        relative = jacobian @ twist
        active = np.empty(m, dtype=np.bool_)
        target = np.zeros(m)
        for i in range(m):
            positive_error = max(errors[i], 0.0)
            # one-sided limit rows: act only when the coordinate would leave the range this step
            active[i] = equality[i] or relative[i] * timestep_s + positive_error < 0.0
            if is_limit[i]:
                target[i] = -positive_error / timestep_s
        for _ in range(2):
            index = np.flatnonzero(active)
            if index.shape[0] == 0:
                break
            impulse = _solve(_subset(matrix, index), target[index] - relative[index], regularization)
            correction = np.ascontiguousarray(weighted[:, index]) @ impulse
            pulling = False
            for a in range(index.shape[0]):
                if is_limit[index[a]] and impulse[a] < 0.0:
                    active[index[a]] = False
                    pulling = True
            if not pulling:
                break
    violated = np.flatnonzero(equality | (errors < 0.0))
    multipliers = _solve(_subset(matrix, violated), -errors[violated], regularization)
    displacement = np.ascontiguousarray(weighted[:, violated]) @ multipliers
    for c in range(k):
        body = order[c]
        if velocities:
            angular[body] = twist[6 * c:6 * c + 3] + correction[6 * c:6 * c + 3]
            linear[body] = twist[6 * c + 3:6 * c + 6] + correction[6 * c + 3:6 * c + 6]
        rotations[body] = _rotation_matrix(displacement[6 * c:6 * c + 3]) @ rotations[body]
        positions[body] = positions[body] + displacement[6 * c + 3:6 * c + 6]
    return True


_warm = False


def warm_up() -> None:
    """Compile both kernels (or load them from numba's cache) on a one-joint problem, with the
    argument types ``ProjectionSolver`` passes; tools/setup.sh runs it, so that the first physics
    node to step a joint does not stall ~15 s compiling, and every ``ProjectionSolver`` calls it
    (once per process), so that none stalls 0.2 s loading. (test_projection_kernel checks that a
    real engine step adds no other signature.)"""
    global _warm
    if _warm:
        return
    rotations = np.concatenate([np.eye(3)[None], np.eye(3)[None]])  # one body and the world
    positions = np.zeros((2, 3))
    index = lambda values: np.array(values, int)  # noqa: E731 (as joints._plan builds them)
    flags = lambda values: np.array(values, bool)  # noqa: E731
    anchors = np.array([np.eye(4)])
    rotation, offset = np.ascontiguousarray(anchors[:, :3, :3]), np.ascontiguousarray(anchors[:, :3, 3])
    errors, jacobian, is_limit, _ = rows(
        rotations, positions, index([1]), index([0]), rotation, offset, rotation, offset, index([0] * 7),
        index([3, 4, 0, 1, 2]), index([1, 1, 2, 2, 2]), flags([False] * 5), flags([True] * 2 + [False] * 3 + [True] * 2),
        index([0, 0]), index([ANGLE, ANGLE]), np.array([-1.0, 1.0]), np.array([1.0, -1.0]), flags([False, False]),
        index([0, 1]), 1, 1e-4)
    project(errors, jacobian, is_limit, index([0]), rotations[:1].copy(), positions[:1].copy(), np.zeros((1, 3)),
            np.zeros((1, 3)), np.array([1.0]), np.ones((1, 3)), 1e-3, True, 1e-10)
    _warm = True


if __name__ == "__main__":
    warm_up()
