"""The engine's per-step state work compiled with numba: quaternion and matrix conversions, the
divergence guard's test, the copy of the last good state, and the hand wrench's turn to the scene frame.

A physics step of a small scene (one moving peg) costs Bullet about 16 us; converting its state
with scipy (``Rotation.from_quat`` / ``from_matrix``, about 10 us a call on any batch size) and
testing it with a dozen numpy reductions cost several times that (bench/loop_cost.md). Here each
is one compiled call of about a microsecond. The conversions are scipy's own formulas
(``Rotation.from_quat(q).as_matrix()`` and ``Rotation.from_matrix(m).as_quat()`` for proper
rotations), so the results agree with scipy to rounding.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def unpack_rows(rows, indices, positions, rotations, linear, angular):
    """Rows (k, 13) of position, quaternion xyzw, linear and angular velocity into the state arrays at ``indices``."""
    for k in range(indices.shape[0]):
        i = indices[k]
        for a in range(3):
            positions[i, a] = rows[k, a]
            linear[i, a] = rows[k, 7 + a]
            angular[i, a] = rows[k, 10 + a]
        _quaternion_to_matrix(rows[k, 3], rows[k, 4], rows[k, 5], rows[k, 6], rotations[i])


@njit(cache=True)
def _quaternion_to_matrix(x, y, z, w, out):
    """As ``Rotation.from_quat([x, y, z, w]).as_matrix()`` (normalised first)."""
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    out[0, 0] = x2 - y2 - z2 + w2
    out[1, 0] = 2 * (xy + zw)
    out[2, 0] = 2 * (xz - yw)
    out[0, 1] = 2 * (xy - zw)
    out[1, 1] = -x2 + y2 - z2 + w2
    out[2, 1] = 2 * (yz + xw)
    out[0, 2] = 2 * (xz + yw)
    out[1, 2] = 2 * (yz - xw)
    out[2, 2] = -x2 - y2 + z2 + w2


@njit(cache=True)
def _matrix_to_quaternion(m, out):
    """As ``Rotation.from_matrix(m).as_quat()`` for a rotation matrix (the largest of the
    diagonal and the trace picks the stable formula)."""
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    choice = 0  # the first largest of (m00, m11, m22, trace), as numpy's argmax
    best = m[0, 0]
    for a in range(1, 3):
        if m[a, a] > best:
            best = m[a, a]
            choice = a
    if trace > best:
        choice = 3
    if choice != 3:
        i = choice
        j = (i + 1) % 3
        k = (j + 1) % 3
        out[i] = 1 - trace + 2 * m[i, i]
        out[j] = m[j, i] + m[i, j]
        out[k] = m[k, i] + m[i, k]
        out[3] = m[k, j] - m[j, k]
    else:
        out[0] = m[2, 1] - m[1, 2]
        out[1] = m[0, 2] - m[2, 0]
        out[2] = m[1, 0] - m[0, 1]
        out[3] = 1 + trace
    norm = np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3])
    for a in range(4):
        out[a] /= norm


@njit(cache=True)
def pack_rows(indices, positions, rotations, linear, angular):
    """The state at ``indices`` as rows (k, 13) of position, quaternion xyzw, linear and angular velocity."""
    rows = np.empty((indices.shape[0], 13))
    for k in range(indices.shape[0]):
        i = indices[k]
        for a in range(3):
            rows[k, a] = positions[i, a]
            rows[k, 7 + a] = linear[i, a]
            rows[k, 10 + a] = angular[i, a]
        _matrix_to_quaternion(rotations[i], rows[k, 3:7])
    return rows


@njit(cache=True)
def matrices_to_quaternions(rotations):
    """Quaternions (n, 4) xyzw of rotation matrices (n, 3, 3)."""
    result = np.empty((rotations.shape[0], 4))
    for n in range(rotations.shape[0]):
        _matrix_to_quaternion(rotations[n], result[n])
    return result


@njit(cache=True)
def frames(positions, rotations, offsets, turns):
    """Poses (n, 3) and (n, 3, 3) of frames fixed to each body: ``positions[i] + rotations[i] @ offsets[i]``,
    ``rotations[i] @ turns[i]`` (e.g. the part frame from the principal frame's state)."""
    n = positions.shape[0]
    out_positions = np.empty((n, 3))
    out_rotations = np.empty((n, 3, 3))
    for i in range(n):
        for r in range(3):
            value = positions[i, r]
            for c in range(3):
                value += rotations[i, r, c] * offsets[i, c]
                total = 0.0
                for s in range(3):
                    total += rotations[i, r, s] * turns[i, s, c]
                out_rotations[i, r, c] = total
            out_positions[i, r] = value
    return out_positions, out_rotations


@njit(cache=True)
def guard_ok(indices, positions, rotations, linear, angular, max_speed2, max_spin2, max_distance2):
    """True when every body at ``indices`` has a finite state within the guard's bounds (squared)."""
    total = 0.0
    for k in range(indices.shape[0]):
        i = indices[k]
        speed2 = 0.0
        spin2 = 0.0
        distance2 = 0.0
        for a in range(3):
            speed2 += linear[i, a] * linear[i, a]
            spin2 += angular[i, a] * angular[i, a]
            distance2 += positions[i, a] * positions[i, a]
            for b in range(3):
                total += rotations[i, a, b]
        # NaN fails every comparison, so a non-finite speed, spin or distance fails here too
        if not (speed2 <= max_speed2 and spin2 <= max_spin2 and distance2 <= max_distance2):
            return False
        total += positions[i, 0] + positions[i, 1] + positions[i, 2] + linear[i, 0] + linear[i, 1] + linear[i, 2] \
            + angular[i, 0] + angular[i, 1] + angular[i, 2]
    return np.isfinite(total)


@njit(cache=True)
def copy_states(positions, rotations, linear, angular, to_positions, to_rotations, to_linear, to_angular):
    """Copy one state's arrays into another's of the same shapes, in place."""
    to_positions[:] = positions
    to_rotations[:] = rotations
    to_linear[:] = linear
    to_angular[:] = angular


@njit(cache=True)
def com_wrench_to_world(rotations, turns, i, fx, fy, fz, tx, ty, tz):
    """A force and a torque given in axes fixed to body i, ``rotations[i] @ turns[i].T`` (the part's COM frame
    from the principal frame's state: ``turns`` the principal2part rotations), in the scene frame: (2, 3)."""
    axes = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            axes[a, b] = rotations[i, a, 0] * turns[i, b, 0] + rotations[i, a, 1] * turns[i, b, 1] \
                + rotations[i, a, 2] * turns[i, b, 2]
    out = np.empty((2, 3))
    for a in range(3):
        out[0, a] = axes[a, 0] * fx + axes[a, 1] * fy + axes[a, 2] * fz
        out[1, a] = axes[a, 0] * tx + axes[a, 1] * ty + axes[a, 2] * tz
    return out


@njit(cache=True)
def keep_if_good(indices, positions, rotations, linear, angular, to_positions, to_rotations, to_linear, to_angular,
                 max_speed2, max_spin2, max_distance2):
    """``guard_ok``, and when it holds ``copy_states`` into the ``to_`` arrays (the last good state), in one call."""
    if not guard_ok(indices, positions, rotations, linear, angular, max_speed2, max_spin2, max_distance2):
        return False
    copy_states(positions, rotations, linear, angular, to_positions, to_rotations, to_linear, to_angular)
    return True


_warm = False


def warm_up() -> None:
    """Compile every function here (or load it from numba's cache) with the argument types the engine
    passes; tools/setup.sh runs it, and every BulletEngine calls it (once per process), so that no
    physics step stalls compiling. (test_state_kernel checks that a real step adds no other signature.)"""
    global _warm
    if _warm:
        return
    positions, rotations = np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1))
    linear, angular = np.zeros((2, 3)), np.zeros((2, 3))
    indices = np.array([1], dtype=np.int64)
    rows = np.zeros((1, 13))
    rows[0, 6] = 1.0
    unpack_rows(rows, indices, positions, rotations, linear, angular)
    pack_rows(indices, positions, rotations, linear, angular)
    matrices_to_quaternions(rotations)
    frames(positions, rotations, positions, rotations)
    guard_ok(indices, positions, rotations, linear, angular, 1.0, 1.0, 1.0)
    copy_states(positions, rotations, linear, angular, positions.copy(), rotations.copy(), linear.copy(), angular.copy())
    keep_if_good(indices, positions, rotations, linear, angular, positions.copy(), rotations.copy(), linear.copy(),
                 angular.copy(), 1.0, 1.0, 1.0)
    com_wrench_to_world(rotations, rotations, 1, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    _warm = True


KERNELS = (unpack_rows, pack_rows, matrices_to_quaternions, frames, guard_ok, copy_states, keep_if_good,
           com_wrench_to_world)


if __name__ == "__main__":
    warm_up()
