"""What a projection-design step does after Bullet's step, in one compiled call: the moving bodies'
states read, projected onto the joints, the jointed ones written back, and the divergence guard's
test with the copy of the last good state.

Three compiled calls and the Python between them (the projection's plan lookup, each call's
argument checks) cost about a third as much as the work itself on the eleven-part mechanism
(bench/loop_cost.md). The results are those of ``bullet_direct.read_states``,
``projection_kernel.project``, ``bullet_direct.write_states`` and ``state_kernel.keep_if_good`` made
one after the other.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from virdas_ros.physics import bullet_direct, projection_kernel, state_kernel
from virdas_ros.physics.numba_cache import depends_on
from virdas_ros.physics.bullet_direct import read_states, write_states
from virdas_ros.physics.projection_kernel import NOT_FINITE, project
from virdas_ros.physics.state_kernel import keep_if_good

READ_FAILED = -1  # a state request failed: nothing projected or written
WRITE_FAILED = -2  # a pose command failed: the states are projected, some bodies not written
# The guard's verdict: the state kept as the last good one; the test failed (nothing kept); not tested.
KEPT, GUARD_FAILED, NOT_TESTED = 1, 0, -1


@njit(cache=True)
def read_project_write(handle, body_ids, moving, jointed, rotations, positions, linear, angular, parent, child,
                       parent_rotation, parent_offset, child_rotation, child_offset, row_joint, row_direction,
                       row_measure, row_special, is_rotation, limit_joint, limit_quantity, limit_bound, limit_sign,
                       limit_cylinder_plane, column_of, order, inverse_mass, inverse_inertia_principal, limit_margin_m,
                       timestep_s, regularization, good_positions, good_rotations, good_linear, good_angular,
                       max_speed2, max_spin2, max_distance2):
    """Read the bodies ``moving``, project them (velocities and positions), write back the bodies
    ``jointed`` and test the moving bodies against the guard's squared bounds, keeping the state in the
    ``good_`` arrays when they hold. Returns (``project``'s outcome, or READ_FAILED / WRITE_FAILED; the
    largest translation [m] and rotation [rad] error of the equality rows before; KEPT, GUARD_FAILED or
    NOT_TESTED). On NOT_FINITE nothing is written: the caller takes the projection's numpy path on the
    states as read."""
    if read_states(handle, body_ids, moving, positions, rotations, linear, angular) != moving.shape[0]:
        return READ_FAILED, 0.0, 0.0, NOT_TESTED
    done, before_m, before_rad = project(
        rotations, positions, linear, angular, parent, child, parent_rotation, parent_offset, child_rotation,
        child_offset, row_joint, row_direction, row_measure, row_special, is_rotation, limit_joint, limit_quantity,
        limit_bound, limit_sign, limit_cylinder_plane, column_of, order, inverse_mass, inverse_inertia_principal,
        limit_margin_m, timestep_s, True, regularization)
    if done == NOT_FINITE:
        return done, before_m, before_rad, NOT_TESTED
    if write_states(handle, body_ids, jointed, positions, rotations, linear, angular) != jointed.shape[0]:
        return WRITE_FAILED, before_m, before_rad, NOT_TESTED
    kept = keep_if_good(moving, positions, rotations, linear, angular, good_positions, good_rotations, good_linear,
                        good_angular, max_speed2, max_spin2, max_distance2)
    return done, before_m, before_rad, KEPT if kept else GUARD_FAILED


depends_on((read_project_write,), bullet_direct, projection_kernel, state_kernel)

_warm = False


def warm_up() -> None:
    """Load (or compile) the call once per process, on a joint-free plan; tools/setup.sh runs it first."""
    global _warm
    if _warm or not bullet_direct.available():
        return
    projection_kernel.warm_up()
    rotations, positions, plan = projection_kernel.warm_up_problem()
    none = np.zeros(0, dtype=np.int64)
    read_project_write(np.uint64(0), np.zeros(0, dtype=np.int32), none, none, rotations, positions, np.zeros((1, 3)),
                       np.zeros((1, 3)), *plan, np.array([0]), np.array([1.0]), np.ones((1, 3)), 1e-4, 1e-3, 1e-10,
                       positions.copy(), rotations.copy(), np.zeros((1, 3)), np.zeros((1, 3)), 1.0, 1.0, 1.0)
    _warm = True


if __name__ == "__main__":
    warm_up()
