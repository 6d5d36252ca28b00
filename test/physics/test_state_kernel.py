"""The numba state kernel (the engine's per-step conversions and guard test) against scipy and numpy."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.physics import state_kernel
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.interface import GuardLimits
from virdas_ros.physics.scene_loader import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def _states(count: int):
    return np.zeros((count, 3)), np.tile(np.eye(3), (count, 1, 1)), np.zeros((count, 3)), np.zeros((count, 3))


def test_unpacking_converts_quaternions_as_scipy_does_and_leaves_other_bodies_alone(rng):
    quaternions = rng.normal(size=(50, 4))  # not normalised: scipy normalises first, so must the kernel
    rows = rng.normal(size=(50, 13))
    rows[:, 3:7] = quaternions
    positions, rotations, linear, angular = _states(60)
    indices = np.arange(5, 55, dtype=np.int64)
    state_kernel.unpack_rows(rows, indices, positions, rotations, linear, angular)
    assert np.allclose(rotations[indices], Rotation.from_quat(quaternions).as_matrix(), rtol=0, atol=1e-15)
    assert np.array_equal(positions[indices], rows[:, :3])
    assert np.array_equal(linear[indices], rows[:, 7:10]) and np.array_equal(angular[indices], rows[:, 10:13])
    untouched = np.r_[0:5, 55:60]
    assert np.array_equal(rotations[untouched], np.tile(np.eye(3), (10, 1, 1))) and not positions[untouched].any()


@pytest.mark.parametrize("angle_rad", [0.0, 1e-8, 0.5, 2.0, np.pi - 1e-6, np.pi])
def test_packing_converts_matrices_as_scipy_does_on_every_branch(rng, angle_rad):
    axes = rng.normal(size=(40, 3))
    axes[:4] = np.eye(3)[[0, 1, 2, 0]]  # half turns about the coordinate axes: each diagonal branch
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    matrices = Rotation.from_rotvec(angle_rad * axes).as_matrix()
    expected = Rotation.from_matrix(matrices).as_quat()
    assert np.allclose(state_kernel.matrices_to_quaternions(matrices), expected, rtol=0, atol=1e-15)
    positions, _, linear, angular = _states(40)
    positions[:], linear[:], angular[:] = rng.normal(size=(3, 40, 3))
    rows = state_kernel.pack_rows(np.arange(40, dtype=np.int64), positions, matrices, linear, angular)
    assert np.allclose(rows[:, 3:7], expected, rtol=0, atol=1e-15)
    assert np.array_equal(rows[:, :3], positions) and np.array_equal(rows[:, 7:10], linear)
    assert np.array_equal(rows[:, 10:13], angular)


def test_frames_are_the_products_of_the_body_poses_and_the_fixed_offsets(rng):
    positions = rng.normal(size=(7, 3))
    rotations = Rotation.random(7, random_state=1).as_matrix()
    offsets, turns = rng.normal(size=(7, 3)), Rotation.random(7, random_state=2).as_matrix()
    frame_positions, frame_rotations = state_kernel.frames(positions, rotations, offsets, turns)
    assert np.allclose(frame_positions, positions + np.einsum("nij,nj->ni", rotations, offsets), atol=1e-14)
    assert np.allclose(frame_rotations, rotations @ turns, atol=1e-14)


@pytest.mark.parametrize("field, row, value, ok", [
    (None, 0, 0.0, True),
    ("linear", 1, 49.9, True), ("linear", 1, 50.1, False), ("angular", 2, 2001.0, False),
    ("positions", 0, 100.1, False), ("positions", 2, np.nan, False), ("linear", 0, np.inf, False),
    ("rotations", 1, np.nan, False), ("rotations", 2, -np.inf, False),
    ("linear", 3, np.nan, True),  # body 3 is not among the tested indices (a fixed part)
])
def test_the_guard_test_agrees_with_the_limits(field, row, value, ok):
    positions, rotations, linear, angular = _states(4)
    arrays = {"positions": positions, "rotations": rotations, "linear": linear, "angular": angular}
    if field is not None:
        arrays[field][row].flat[0] = value
    limits = GuardLimits()
    assert state_kernel.guard_ok(np.arange(3, dtype=np.int64), positions, rotations, linear, angular,
                                 limits.max_speed_m_s ** 2, limits.max_spin_rad_s ** 2, limits.max_distance_m ** 2) is ok


def test_the_warm_up_compiles_the_signatures_a_real_engine_step_uses():
    """The engine warms the kernel up when it is made; its steps, rollbacks and outputs must find every
    function compiled (another argument type would compile a second specialization inside a step)."""
    state_kernel.warm_up()
    before = [list(kernel.signatures) for kernel in state_kernel.KERNELS]
    for scene in ("peg_in_hole.yaml", "mechanism.yaml"):
        engine = BulletEngine(load_scene(SCENES / scene))
        engine.step(3)
        engine.part_outputs()
        engine.set_state(engine.get_state())
        engine.mode = "geometric"
        engine.step(2)
        engine.close()
    assert [list(kernel.signatures) for kernel in state_kernel.KERNELS] == before
    assert all(len(signatures) == 1 for signatures in before), before
