"""The batched joint projection compiled with numba: the same rows and solve as
``ProjectionSolver``'s numpy path, in loops over joints and rows.

The numpy path evaluates all joints at once, but on a scene like the mechanism (8 joints, about
30 rows) its ~150 array operations on tiny arrays cost half a physics step in call overhead alone
(bench/report.md, "Profile of a projection-design step"). Here the same arithmetic runs in one
compiled call per projection (``project``: rows, both solves and the write-back). The 3x3
products are written out as loops: numba's ``@`` on arrays this small costs a BLAS call each, more
than the arithmetic. A row touches two bodies (child and parent), so the rows are kept as two
6-column blocks each and the mass-weighted products use only those blocks, not the dense
Jacobian. Compiled once per machine (``cache=True`` keeps the machine code next to this file, or
in numba's user cache when that is read-only).

Arguments are the arrays of ``projection._Plan`` and ``joints.BodyStates``; see there for their
meaning. A body index equal to the number of bodies (``rotations.shape[0]``) is the world
(identity, origin), which joints to the world or to a fixed part use as parent; arrays padded
with that body (``rows``' callers on the numpy path) give the same results.
"""

from __future__ import annotations

import numpy as np
from numba import njit

AXIAL, PLANE, ANGLE = 0, 1, 2  # the quantity a limit bounds (projection._AXIAL, ... are these)
# What ``project`` did: projected the states; found no rows; found rows but no body to move;
# found a non-finite input and changed nothing (ProjectionSolver then takes its numpy path).
PROJECTED, NO_ROWS, NO_MOBILE, NOT_FINITE = 0, 1, 2, 3


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _rotation_vector(relative, out):
    """As ``joint_motion.rotation_vector`` (and ``projection._batched_rotation_vectors``), into ``out``."""
    trace = relative[0, 0] + relative[1, 1] + relative[2, 2]
    angle = np.arccos(min(max((trace - 1.0) * 0.5, -1.0), 1.0))
    skew = (relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1])
    if angle < 1e-6:
        for a in range(3):
            out[a] = 0.5 * skew[a]
        return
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
        scaled = angle * axis / np.linalg.norm(axis)
        for a in range(3):
            out[a] = scaled[a]
        return
    factor = angle / (2.0 * np.sin(angle))
    for a in range(3):
        out[a] = factor * skew[a]


@njit(cache=True)
def _rotation_matrix(x0, x1, x2, out):
    """As ``projection._batched_rotation_matrices`` for one vector (Rodrigues), into ``out`` (3, 3)."""
    for a in range(3):
        for b in range(3):
            out[a, b] = 1.0 if a == b else 0.0
    angle = np.sqrt(x0 ** 2 + x1 ** 2 + x2 ** 2)
    if angle < 1e-12:
        return
    x, y, z = x0 / angle, x1 / angle, x2 / angle
    skew = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))  # a tuple: no array to allocate
    sine, versine = np.sin(angle), 1.0 - np.cos(angle)
    for a in range(3):
        for b in range(3):
            square = skew[a][0] * skew[0][b] + skew[a][1] * skew[1][b] + skew[a][2] * skew[2][b]
            out[a, b] += sine * skew[a][b] + versine * square


@njit(cache=True)
def _frame(rotations, positions, body, local_rotation, local_offset, rotation_out, origin_out):
    """A frame fixed to ``body`` (the world when ``body`` is past the last body) in the scene frame:
    ``rotation_out = R_body @ local_rotation``, ``origin_out = R_body @ local_offset + x_body``."""
    if body >= rotations.shape[0]:
        for a in range(3):
            origin_out[a] = local_offset[a]
            for b in range(3):
                rotation_out[a, b] = local_rotation[a, b]
        return
    for a in range(3):
        origin_out[a] = (rotations[body, a, 0] * local_offset[0] + rotations[body, a, 1] * local_offset[1]
                         + rotations[body, a, 2] * local_offset[2]) + positions[body, a]
        for b in range(3):
            rotation_out[a, b] = (rotations[body, a, 0] * local_rotation[0, b] + rotations[body, a, 1] * local_rotation[1, b]
                                  + rotations[body, a, 2] * local_rotation[2, b])


@njit(cache=True)
def _block_rows(rotations, positions, parent, child, parent_rotation, parent_offset, child_rotation, child_offset, row_joint,
                row_direction, row_measure, row_special, is_rotation, limit_joint, limit_quantity, limit_bound, limit_sign,
                limit_cylinder_plane, column_of, k, limit_margin_m):
    """The rows of ``rows`` with each row's Jacobian as its two body blocks: errors (m,), blocks
    (m, 2, 6) of the child (0) and the parent (1) in twist order (omega, v), their columns (m, 2)
    (-1: not a moving body of the solve), is_limit (m,), is_rotation (m,)."""
    joints = parent.shape[0]
    e = row_direction.shape[0]
    candidates = row_joint.shape[0]
    vectors = np.zeros((joints, 7, 3))  # scene axes, parent anchor axes, x_c x z_p
    measures = np.empty((joints, 3, 3))  # relative rotation vector, z_p x z_c, anchor offset
    origin_c = np.empty((joints, 3))
    axes_c = np.empty((joints, 3, 3))
    rotation_p = np.empty((3, 3))
    rotation_c = np.empty((3, 3))
    origin_p = np.empty(3)
    relative = np.empty((3, 3))
    for j in range(joints):
        _frame(rotations, positions, parent[j], parent_rotation[j], parent_offset[j], rotation_p, origin_p)
        _frame(rotations, positions, child[j], child_rotation[j], child_offset[j], rotation_c, origin_c[j])
        for a in range(3):
            vectors[j, a, a] = 1.0
            for b in range(3):
                vectors[j, 3 + a, b] = rotation_p[b, a]
                axes_c[j, a, b] = rotation_c[b, a]
        x_c, z_p, z_c = axes_c[j, 0], vectors[j, 5], axes_c[j, 2]
        vectors[j, 6, 0] = x_c[1] * z_p[2] - x_c[2] * z_p[1]
        vectors[j, 6, 1] = x_c[2] * z_p[0] - x_c[0] * z_p[2]
        vectors[j, 6, 2] = x_c[0] * z_p[1] - x_c[1] * z_p[0]
        for a in range(3):
            for b in range(3):  # rotation_c @ rotation_p.T
                relative[a, b] = rotation_c[a, 0] * rotation_p[b, 0] + rotation_c[a, 1] * rotation_p[b, 1] \
                    + rotation_c[a, 2] * rotation_p[b, 2]
        _rotation_vector(relative, measures[j, 0])
        measures[j, 1, 0] = z_p[1] * z_c[2] - z_p[2] * z_c[1]
        measures[j, 1, 1] = z_p[2] * z_c[0] - z_p[0] * z_c[2]
        measures[j, 1, 2] = z_p[0] * z_c[1] - z_p[1] * z_c[0]
        for a in range(3):
            measures[j, 2, a] = origin_c[j, a] - origin_p[a]
    errors = np.empty(candidates)
    directions = np.empty((candidates, 3))
    keep = np.ones(candidates, dtype=np.bool_)
    for i in range(e):
        j = row_joint[i]
        d = vectors[j, row_direction[i]]
        for a in range(3):
            directions[i, a] = d[a]
        if row_special[i]:
            x_c, z_p = axes_c[j, 0], vectors[j, 5]
            errors[i] = x_c[0] * z_p[0] + x_c[1] * z_p[1] + x_c[2] * z_p[2]
        else:
            measure = measures[j, row_measure[i]]
            errors[i] = d[0] * measure[0] + d[1] * measure[1] + d[2] * measure[2]
    in_plane = np.empty(3)
    for n in range(candidates - e):
        j = limit_joint[n]
        z_p, offset = vectors[j, 5], measures[j, 2]
        axial = z_p[0] * offset[0] + z_p[1] * offset[1] + z_p[2] * offset[2]
        for a in range(3):
            in_plane[a] = offset[a] - axial * z_p[a]
        radius = np.sqrt(in_plane[0] * in_plane[0] + in_plane[1] * in_plane[1] + in_plane[2] * in_plane[2])
        x_c, y_c, z_c = axes_c[j, 0], axes_c[j, 1], axes_c[j, 2]
        if limit_cylinder_plane[n]:
            angle = np.arctan2(y_c[0] * z_p[0] + y_c[1] * z_p[1] + y_c[2] * z_p[2],
                               z_c[0] * z_p[0] + z_c[1] * z_p[1] + z_c[2] * z_p[2])
            axis = x_c
        else:
            x_p, y_p = vectors[j, 3], vectors[j, 4]
            angle = np.arctan2(y_p[0] * x_c[0] + y_p[1] * x_c[1] + y_p[2] * x_c[2],
                               x_p[0] * x_c[0] + x_p[1] * x_c[1] + x_p[2] * x_c[2])
            axis = z_p
        quantity = limit_quantity[n]
        sign = limit_sign[n]
        if quantity == AXIAL:
            value = axial
            for a in range(3):
                directions[e + n, a] = sign * z_p[a]
        elif quantity == PLANE:
            value = radius
            scale = radius if radius > 1e-12 else 1.0
            for a in range(3):
                directions[e + n, a] = sign * (in_plane[a] / scale)
        else:
            value = angle
            for a in range(3):
                directions[e + n, a] = sign * axis[a]
        errors[e + n] = sign * (value - limit_bound[n])
        keep[e + n] = errors[e + n] <= limit_margin_m and (quantity != PLANE or radius > 1e-12)
    m = 0
    for i in range(candidates):
        if keep[i]:
            m += 1
    out_errors = np.empty(m)
    blocks = np.zeros((m, 2, 6))
    columns = np.full((m, 2), -1, dtype=np.int64)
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
        for side in range(2):
            body = child[j] if side == 0 else parent[j]
            sign = 1.0 if side == 0 else -1.0
            column = column_of[body]
            if column >= k:  # the world, a fixed part, or a part held still
                continue
            columns[r, side] = column
            if is_rotation[i]:
                for a in range(3):
                    blocks[r, side, a] = sign * d[a]
            else:
                lx = origin_c[j, 0] - positions[body, 0]
                ly = origin_c[j, 1] - positions[body, 1]
                lz = origin_c[j, 2] - positions[body, 2]
                blocks[r, side, 0] = sign * (ly * d[2] - lz * d[1])
                blocks[r, side, 1] = sign * (lz * d[0] - lx * d[2])
                blocks[r, side, 2] = sign * (lx * d[1] - ly * d[0])
                for a in range(3):
                    blocks[r, side, 3 + a] = sign * d[a]
        r += 1
    return out_errors, blocks, columns, out_limit, out_rotation


@njit(cache=True)
def rows(rotations, positions, parent, child, parent_rotation, parent_offset, child_rotation, child_offset, row_joint,
         row_direction, row_measure, row_special, is_rotation, limit_joint, limit_quantity, limit_bound, limit_sign,
         limit_cylinder_plane, column_of, k, limit_margin_m):
    """Errors (m,), Jacobian (m, 6k), is_limit (m,), is_rotation (m,) of the equality rows and of
    the limit rows within ``limit_margin_m``, as ``ProjectionSolver._rows`` computes them."""
    errors, blocks, columns, is_limit, out_rotation = _block_rows(
        rotations, positions, parent, child, parent_rotation, parent_offset, child_rotation, child_offset, row_joint,
        row_direction, row_measure, row_special, is_rotation, limit_joint, limit_quantity, limit_bound, limit_sign,
        limit_cylinder_plane, column_of, k, limit_margin_m)
    jacobian = np.zeros((errors.shape[0], 6 * k))
    for r in range(errors.shape[0]):
        for side in range(2):
            column = columns[r, side]
            if column >= 0:
                for a in range(6):
                    jacobian[r, 6 * column + a] = blocks[r, side, a]
    return errors, jacobian, is_limit, out_rotation


@njit(cache=True)
def _cholesky(matrix):
    """The upper Cholesky factor U (``matrix = U.T @ U``) of a symmetric matrix, in a new array; its
    first element NaN when the matrix is not numerically positive definite.

    Row by row with contiguous updates (no chain of dependent sums), skipping zeros."""
    n = matrix.shape[0]
    upper = np.zeros((n, n))
    for i in range(n):
        for j in range(i, n):
            upper[i, j] = matrix[i, j]
    for k in range(n):
        pivot = upper[k, k]
        if not pivot > 0.0:  # also NaN
            upper[0, 0] = np.nan
            return upper
        pivot = np.sqrt(pivot)
        upper[k, k] = pivot
        for i in range(k + 1, n):
            upper[k, i] /= pivot
        for j in range(k + 1, n):
            factor = upper[k, j]
            if factor != 0.0:
                for i in range(j, n):
                    upper[j, i] -= factor * upper[k, i]
    return upper


@njit(cache=True)
def _solve(upper, x):
    """``x`` overwritten with the solution of ``upper.T @ upper @ solution = x`` (``upper``: a Cholesky factor)."""
    n = x.shape[0]
    for k in range(n):  # U.T y = rhs
        x[k] /= upper[k, k]
        value = x[k]
        if value != 0.0:
            for i in range(k + 1, n):
                x[i] -= upper[k, i] * value
    for i in range(n - 1, -1, -1):  # U x = y
        total = x[i]
        for s in range(i + 1, n):
            total -= upper[i, s] * x[s]
        x[i] = total / upper[i, i]


@njit(cache=True)
def _root(link, column):
    while link[column] != column:
        column = link[column]
    return column


@njit(cache=True)
def _row_groups(columns, k):
    """Each row's group (m,): the rows of a group share bodies (through one another), rows of two groups none,
    so that J M^-1 J^T is block diagonal in the groups. A group is named by its smallest column (k + the row for
    a row that moves no body)."""
    link = np.arange(k)
    m = columns.shape[0]
    for r in range(m):
        a, b = columns[r, 0], columns[r, 1]
        if a >= 0 and b >= 0:
            root_a, root_b = _root(link, a), _root(link, b)
            if root_a != root_b:
                link[max(root_a, root_b)] = min(root_a, root_b)
    group = np.empty(m, dtype=np.int64)
    for r in range(m):
        column = columns[r, 0] if columns[r, 0] >= 0 else columns[r, 1]
        group[r] = _root(link, column) if column >= 0 else k + r
    return group


@njit(cache=True, inline="always")
def _entry(blocks, weighted, columns, a, b):
    """(J M^-1 J^T)[a, b]: the rows meet only in the bodies they share."""
    total = 0.0
    for s in range(2):
        column = columns[a, s]
        if column < 0:
            continue
        for t in range(2):
            if columns[b, t] == column:
                for c in range(6):
                    total += blocks[a, s, c] * weighted[b, t, c]
    return total


@njit(cache=True)
def _factor(blocks, weighted, columns, group, index, regularization):
    """J M^-1 J^T of the rows ``index`` (ascending), Tikhonov-regularized relative to its mean diagonal (as
    ``ProjectionSolver._solve``), factored block by block: its groups' rows never meet, so each diagonal block
    has its own Cholesky factor. Returns (the positions in ``index`` ordered by group, each group's start in
    that order, the factors (each group's upper factor on the diagonal of an (n, n) array in that order),
    whether every block was positive definite, the regularization added to the diagonal)."""
    n = index.shape[0]
    scale = 0.0
    for a in range(n):
        scale += _entry(blocks, weighted, columns, index[a], index[a])
    shift = regularization * max(scale / max(n, 1), 1e-30)
    # a counting sort of the positions by group, stable: each group's rows in their order
    largest = 0
    for r in range(group.shape[0]):
        largest = max(largest, group[r])
    counts = np.zeros(largest + 2, dtype=np.int64)
    for a in range(n):
        counts[group[index[a]] + 1] += 1
    starts = np.empty(n + 1, dtype=np.int64)
    groups = 0
    starts[0] = 0
    for name in range(1, counts.shape[0]):
        if counts[name] > 0:
            groups += 1
            starts[groups] = starts[groups - 1] + counts[name]
        counts[name] += counts[name - 1]
    positions = np.empty(n, dtype=np.int64)
    for a in range(n):
        name = group[index[a]]
        positions[counts[name]] = a
        counts[name] += 1
    starts = starts[:groups + 1]
    factors = np.empty((n, n))  # in the group order; only the diagonal blocks are set
    positive = True
    for g in range(groups):
        first, count = starts[g], starts[g + 1] - starts[g]
        block = np.empty((count, count))
        for i in range(count):
            ri = index[positions[first + i]]
            block[i, i] = _entry(blocks, weighted, columns, ri, ri) + shift
            for j in range(i + 1, count):
                value = _entry(blocks, weighted, columns, ri, index[positions[first + j]])
                block[i, j] = value
                block[j, i] = value
        upper = _cholesky(block)
        if np.isnan(upper[0, 0]):
            positive = False
        factors[first:first + count, first:first + count] = upper
    return positions, starts, factors, positive, shift


@njit(cache=True)
def _solve_factored(blocks, weighted, columns, index, factor, rhs):
    """The solution of (J M^-1 J^T of the rows ``index``, regularized) x = rhs with ``_factor``'s factors, or,
    when a block was not positive definite, LU's on the whole matrix."""
    positions, starts, factors, positive, shift = factor
    n = index.shape[0]
    if not positive:
        # Singular despite the regularization, or not finite (an overflow): numba raises
        # np.linalg.LinAlgError, and ProjectionSolver falls back to its numpy path.
        matrix = np.empty((n, n))
        for a in range(n):
            for b in range(a, n):
                value = _entry(blocks, weighted, columns, index[a], index[b])
                matrix[a, b] = value
                matrix[b, a] = value
            matrix[a, a] += shift
        return np.linalg.solve(matrix, rhs)
    ordered = np.empty(n)  # rhs in the group order, solved block by block in place
    for a in range(n):
        ordered[a] = rhs[positions[a]]
    for g in range(starts.shape[0] - 1):
        first, end = starts[g], starts[g + 1]
        _solve(factors[first:end, first:end], ordered[first:end])
    x = np.empty(n)
    for a in range(n):
        x[positions[a]] = ordered[a]
    return x


@njit(cache=True)
def _finite(values):
    """Whether every element of a 1-D array is finite (without np.isfinite's temporary array)."""
    total = 0.0
    for value in values:
        total += value * 0.0  # 0 for a finite value, NaN for NaN and infinities
    return total == 0.0


@njit(cache=True)
def _same(a, b):
    if a.shape[0] != b.shape[0]:
        return False
    for i in range(a.shape[0]):
        if a[i] != b[i]:
            return False
    return True


@njit(cache=True)
def _apply(weighted, columns, index, multipliers, k):
    """sum over the rows ``index`` of their weighted blocks times ``multipliers``: (k, 6), M^-1 J^T lambda."""
    out = np.zeros((k, 6))
    for a in range(index.shape[0]):
        r = index[a]
        for side in range(2):
            column = columns[r, side]
            if column >= 0:
                for b in range(6):
                    out[column, b] += weighted[r, side, b] * multipliers[a]
    return out


@njit(cache=True)
def project(rotations, positions, linear, angular, parent, child, parent_rotation, parent_offset, child_rotation,
            child_offset, row_joint, row_direction, row_measure, row_special, is_rotation, limit_joint, limit_quantity,
            limit_bound, limit_sign, limit_cylinder_plane, column_of, order, inverse_mass, inverse_inertia_principal,
            limit_margin_m, timestep_s, velocities, regularization):
    """Project the bodies ``order`` (rotations, positions, velocities: modified in place) onto the
    joints' rows: the velocity impulse with one-sided limit rows (two active-set passes), then one
    Gauss-Newton position step on the violated rows, as ``ProjectionSolver.project``.

    Returns (what it did: PROJECTED, NO_ROWS, NO_MOBILE or NOT_FINITE; the largest translation [m]
    and rotation [rad] error of the equality rows before). NOT_FINITE (an input not finite: a
    diverging step, which the numpy path carries on to the engine's guard) changes nothing;
    nothing is written either when a solve raises: the states are written only once both solves
    are done."""
    k = order.shape[0]
    errors, blocks, columns, is_limit, row_rotation = _block_rows(
        rotations, positions, parent, child, parent_rotation, parent_offset, child_rotation, child_offset, row_joint,
        row_direction, row_measure, row_special, is_rotation, limit_joint, limit_quantity, limit_bound, limit_sign,
        limit_cylinder_plane, column_of, k, limit_margin_m)
    m = errors.shape[0]
    if m == 0:
        return NO_ROWS, 0.0, 0.0
    before_m, before_rad = 0.0, 0.0
    for r in range(m):
        if not np.isfinite(errors[r]):
            return NOT_FINITE, before_m, before_rad
        if not is_limit[r]:
            if row_rotation[r]:
                before_rad = max(before_rad, abs(errors[r]))
            else:
                before_m = max(before_m, abs(errors[r]))
    if k == 0:
        return NO_MOBILE, before_m, before_rad
    if not _finite(blocks.reshape(blocks.size)):
        return NOT_FINITE, before_m, before_rad
    for c in range(k):
        body = order[c]
        if not (_finite(rotations[body].reshape(9)) and _finite(linear[body]) and _finite(angular[body])):
            return NOT_FINITE, before_m, before_rad
    inverse_inertia = np.empty((k, 3, 3))  # R diag(I^-1) R^T of each moving body
    for c in range(k):
        rotation = rotations[order[c]]
        for a in range(3):
            for b in range(3):
                inverse_inertia[c, a, b] = (rotation[a, 0] * inverse_inertia_principal[c, 0] * rotation[b, 0]
                                            + rotation[a, 1] * inverse_inertia_principal[c, 1] * rotation[b, 1]
                                            + rotation[a, 2] * inverse_inertia_principal[c, 2] * rotation[b, 2])
    weighted = np.zeros((m, 2, 6))  # M^-1 J^T, by row and block
    for r in range(m):
        for side in range(2):
            column = columns[r, side]
            if column < 0:
                continue
            for a in range(3):
                weighted[r, side, a] = (inverse_inertia[column, a, 0] * blocks[r, side, 0]
                                        + inverse_inertia[column, a, 1] * blocks[r, side, 1]
                                        + inverse_inertia[column, a, 2] * blocks[r, side, 2])
                weighted[r, side, 3 + a] = inverse_mass[column] * blocks[r, side, 3 + a]
    group = _row_groups(columns, k)
    twist = np.empty((k, 6))
    correction = np.zeros((k, 6))
    factored = np.empty(0, dtype=np.int64)  # the rows of the factor below (none yet)
    factor = _factor(blocks, weighted, columns, group, factored, regularization)
    if velocities:
        for c in range(k):
            for a in range(3):
                twist[c, a] = angular[order[c], a]
                twist[c, 3 + a] = linear[order[c], a]
        relative = np.zeros(m)
        for r in range(m):
            total = 0.0
            for side in range(2):
                column = columns[r, side]
                if column >= 0:
                    for a in range(6):
                        total += blocks[r, side, a] * twist[column, a]
            relative[r] = total
        active = np.empty(m, dtype=np.bool_)
        target = np.zeros(m)
        for i in range(m):
            positive_error = max(errors[i], 0.0)
            # one-sided limit rows: act only when the coordinate would leave the range this step
            active[i] = (not is_limit[i]) or relative[i] * timestep_s + positive_error < 0.0
            if is_limit[i]:
                target[i] = -positive_error / timestep_s
        for _ in range(2):
            index = np.flatnonzero(active)
            if index.shape[0] == 0:
                break
            if not _same(index, factored):
                factored = index
                factor = _factor(blocks, weighted, columns, group, index, regularization)
            impulse = _solve_factored(blocks, weighted, columns, index, factor, target[index] - relative[index])
            correction = _apply(weighted, columns, index, impulse, k)
            pulling = False
            for a in range(index.shape[0]):
                if is_limit[index[a]] and impulse[a] < 0.0:
                    active[index[a]] = False
                    pulling = True
            if not pulling:
                break
    violated = np.flatnonzero(~is_limit | (errors < 0.0))
    if not _same(violated, factored):  # usually the velocity step's rows: its factor serves again
        factor = _factor(blocks, weighted, columns, group, violated, regularization)
    multipliers = _solve_factored(blocks, weighted, columns, violated, factor, -errors[violated])
    displacement = _apply(weighted, columns, violated, multipliers, k)
    turned = np.empty((3, 3))
    turn = np.empty((3, 3))
    for c in range(k):
        body = order[c]
        if velocities:
            for a in range(3):
                angular[body, a] = twist[c, a] + correction[c, a]
                linear[body, a] = twist[c, 3 + a] + correction[c, 3 + a]
        _rotation_matrix(displacement[c, 0], displacement[c, 1], displacement[c, 2], turn)
        for a in range(3):
            for b in range(3):
                turned[a, b] = turn[a, 0] * rotations[body, 0, b] + turn[a, 1] * rotations[body, 1, b] \
                    + turn[a, 2] * rotations[body, 2, b]
        rotations[body] = turned
        for a in range(3):
            positions[body, a] = positions[body, a] + displacement[c, 3 + a]
    return PROJECTED, before_m, before_rad


_warm = False


def warm_up_problem() -> tuple[np.ndarray, np.ndarray, tuple]:
    """One body on a joint to the world (rotations, positions, the row arguments), with the argument
    types ``ProjectionSolver`` passes: the problem the warm-ups compile on."""
    rotations = np.eye(3)[None].copy()  # one body; index 1 is the world
    positions = np.zeros((1, 3))
    index = lambda values: np.array(values, int)  # noqa: E731 (as projection._Plan builds them)
    flags = lambda values: np.array(values, bool)  # noqa: E731
    anchors = np.array([np.eye(4)])
    rotation, offset = np.ascontiguousarray(anchors[:, :3, :3]), np.ascontiguousarray(anchors[:, :3, 3])
    plan = (index([1]), index([0]), rotation, offset, rotation, offset, index([0] * 7),
            index([3, 4, 0, 1, 2]), index([1, 1, 2, 2, 2]), flags([False] * 5), flags([True] * 2 + [False] * 3 + [True] * 2),
            index([0, 0]), index([ANGLE, ANGLE]), np.array([-1.0, 1.0]), np.array([1.0, -1.0]), flags([False, False]),
            index([0, 1]))
    return rotations, positions, plan


def warm_up() -> None:
    """Compile both kernels (or load them from numba's cache) on a one-joint problem, with the
    argument types ``ProjectionSolver`` passes; tools/setup.sh runs it, so that the first physics
    node to step a joint does not stall ~15 s compiling, and every ``ProjectionSolver`` calls it
    (once per process), so that none stalls 0.2 s loading. (test_projection_kernel checks that a
    real engine step adds no other signature.)"""
    global _warm
    if _warm:
        return
    rotations, positions, plan = warm_up_problem()
    rows(rotations, positions, *plan, 1, 1e-4)
    project(rotations, positions, np.zeros((1, 3)), np.zeros((1, 3)), *plan, np.array([0]), np.array([1.0]), np.ones((1, 3)),
            1e-4, 1e-3, True, 1e-10)
    _warm = True


if __name__ == "__main__":
    warm_up()
