"""The numba projection kernel's rotation helpers against the scalar numpy ones they mirror.

(The kernel's rows and projection are checked against the joint-by-joint specification in
test_reference_engine.py, ``test_the_batched_projection_equals_the_joint_by_joint_specification``.)
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.joint_motion import rotation_matrix, rotation_vector
from virdas_ros.physics import projection_kernel
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.projection import ProjectionSolver
from virdas_ros.physics.scene_loader import load_scene

MECHANISM = Path(__file__).resolve().parents[2] / "scenes" / "mechanism.yaml"  # all eight joint types


@pytest.mark.parametrize("angle_rad", [0.0, 1e-9, 1e-7, 0.3, 2.0, np.pi - 1e-3, np.pi - 5e-5, np.pi])
def test_the_rotation_vector_matches_the_scalar_formula_on_every_branch(rng, angle_rad):
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        matrix = Rotation.from_rotvec(angle_rad * axis).as_matrix()
        expected = rotation_vector(matrix)
        result = np.empty(3)
        projection_kernel._rotation_vector(matrix, result)
        assert np.allclose(result, expected, atol=1e-12)
        # and it is the rotation itself; within 1e-4 rad of a half turn the axis comes from the
        # symmetric part alone, which is off by the order of pi - angle
        assert np.allclose(Rotation.from_rotvec(expected).as_matrix(), matrix, atol=1e-6 if angle_rad < np.pi - 1e-4 else 2e-4)


@pytest.mark.parametrize("scale", [0.0, 1e-13, 1e-6, 0.5, 3.0])
def test_the_rotation_matrix_matches_rodrigues(rng, scale):
    for _ in range(20):
        vector = rng.normal(size=3) * scale
        result = np.empty((3, 3))
        projection_kernel._rotation_matrix(*vector.tolist(), result)
        assert np.allclose(result, rotation_matrix(vector), atol=1e-14)


def test_the_warm_up_compiles_the_signatures_a_real_engine_step_uses():
    """tools/setup.sh compiles the kernels with warm_up(); an engine step must find them compiled
    (a different argument type would compile a second specialization, ~15 s, in a running node)."""
    projection_kernel.warm_up()
    signatures = (list(projection_kernel.rows.signatures), list(projection_kernel.project.signatures))
    engine = BulletEngine(load_scene(MECHANISM))
    engine.step(3)
    engine.close()
    assert (list(projection_kernel.rows.signatures), list(projection_kernel.project.signatures)) == signatures
    assert all(len(s) == 1 for s in signatures), signatures


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e300])
def test_a_diverging_state_gives_the_numpy_paths_non_finite_result_not_an_exception(bad):
    """The engine's guard rolls back a step whose states are not finite. Fed NaN, inf or an
    overflowing 1e300, the kernel raised from inside numba's LAPACK wrapper instead, which would
    have ended the physics node's step with a traceback; now it hands the step to the numpy path."""
    engine = BulletEngine(load_scene(MECHANISM))
    records = list(engine._joints.values())
    outcomes = []
    for compiled in (True, False):
        states = engine._states.copy()
        states.positions[engine._dynamic[0]] = bad
        states.linear[engine._dynamic[1]] = bad
        with np.errstate(all="ignore"):
            ProjectionSolver(compiled=compiled).project(records, states, engine.bodies, 1e-3)
        outcomes.append(np.isfinite(states.positions).all() and np.isfinite(states.linear).all())
    engine.close()
    assert outcomes == [False, False]
