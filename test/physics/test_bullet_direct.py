"""The compiled state calls against PyBullet's own per-body calls: the same values read, the same
world after a write, and an engine stepping the same states bit for bit with either."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.physics import bullet_direct, step_kernel
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.scene_loader import load_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"

pytestmark = pytest.mark.skipif(not bullet_direct.available(),
                                reason="this pybullet build has no symbol table to find its client handles")


@pytest.fixture
def world():
    """A DIRECT client with five boxes at random poses and velocities."""
    client = pybullet.connect(pybullet.DIRECT)
    rng = np.random.default_rng(7)
    shape = pybullet.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.01, 0.02, 0.03], physicsClientId=client)
    ids = []
    for _ in range(5):
        body = pybullet.createMultiBody(0.3, shape, basePosition=rng.normal(size=3).tolist(),
                                        baseOrientation=Rotation.random(random_state=rng).as_quat().tolist(),
                                        physicsClientId=client)
        pybullet.resetBaseVelocity(body, rng.normal(size=3).tolist(), rng.normal(size=3).tolist(), client)
        ids.append(body)
    yield client, ids
    pybullet.disconnect(client)


def pybullet_rows(client: int, ids: list[int]) -> np.ndarray:
    return np.array([[*p, *q, *v, *w] for (p, q), (v, w) in
                     ((pybullet.getBasePositionAndOrientation(i, client), pybullet.getBaseVelocity(i, client)) for i in ids)])


def test_a_read_gives_what_pybullets_getters_give(world):
    client, ids = world
    handle = bullet_direct.client_handle(client, ids)
    assert handle is not None
    rows = np.zeros((len(ids), 13))
    assert bullet_direct.read_rows(np.uint64(handle), np.array(ids, dtype=np.int32), rows) == len(ids)
    np.testing.assert_array_equal(rows, pybullet_rows(client, ids))


def test_a_write_leaves_the_world_as_pybullets_two_reset_calls_do(world):
    client, ids = world
    handle = np.uint64(bullet_direct.client_handle(client, ids))
    rng = np.random.default_rng(11)
    rows = np.hstack([rng.normal(size=(len(ids), 3)), Rotation.random(len(ids), random_state=rng).as_quat(),
                      rng.normal(size=(len(ids), 6))])
    saved = pybullet.saveState(physicsClientId=client)
    for body, row in zip(ids, rows.tolist()):
        pybullet.resetBasePositionAndOrientation(body, row[0:3], row[3:7], client)
        pybullet.resetBaseVelocity(body, row[7:10], row[10:13], client)
    by_pybullet = pybullet_rows(client, ids)
    pybullet.stepSimulation(client)
    stepped_by_pybullet = pybullet_rows(client, ids)
    pybullet.restoreState(saved, physicsClientId=client)
    assert bullet_direct.write_rows(handle, np.array(ids, dtype=np.int32), rows) == len(ids)
    np.testing.assert_array_equal(pybullet_rows(client, ids), by_pybullet)
    pybullet.stepSimulation(client)
    np.testing.assert_array_equal(pybullet_rows(client, ids), stepped_by_pybullet)


def test_a_read_of_an_unknown_body_stops_there_and_says_how_many_it_read(world):
    client, ids = world
    handle = np.uint64(bullet_direct.client_handle(client, ids))
    rows = np.full((3, 13), -7.0)
    assert bullet_direct.read_rows(handle, np.array([ids[0], 999, ids[1]], dtype=np.int32), rows) == 1
    np.testing.assert_array_equal(rows[0], pybullet_rows(client, ids[:1])[0])
    assert np.all(rows[1:] == -7.0)


def test_no_handle_for_a_client_that_is_not_connected():
    assert bullet_direct.client_handle(1000, [0]) is None
    assert bullet_direct.client_handle(-1, [0]) is None
    assert bullet_direct.client_handle(5000, [0]) is None


def test_symbol_values_need_each_name_whole_and_once():
    entry = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("section", "<u2"), ("value", "<u8"),
                      ("size", "<u8")])
    strings = b"\0xtable\0table\0anchor\0"
    table = np.zeros(3, dtype=entry)
    table["name"] = [strings.index(b"xtable"), strings.index(b"\0table") + 1, strings.index(b"anchor")]
    table["value"] = [5, 40, 70]
    assert bullet_direct._symbol_values(table.tobytes(), strings, ("table", "anchor")) == {"table": 40, "anchor": 70}
    assert bullet_direct._symbol_values(table.tobytes(), strings, ("missing",)) is None


@pytest.mark.parametrize("scene", ["mechanism", "peg_in_hole"])
def test_an_engine_steps_the_same_states_with_the_compiled_calls_as_with_pybullets(scene):
    """Bit for bit, 300 steps with a part pushed: the compiled calls change the cost, not the physics."""
    engines = [BulletEngine(load_scene(SCENES / f"{scene}.yaml")) for _ in range(2)]
    try:
        assert engines[0]._direct_handle is not None
        engines[1]._direct_handle = None  # PyBullet's per-body calls
        part = {"mechanism": "slider", "peg_in_hole": "peg"}[scene]
        for k in range(300):
            for engine in engines:
                engine.apply_wrench(part, [0.3 * np.sin(0.02 * k), 0.1, 0.5], [0.0, 0.0, 0.002])
                assert engine.step(1).ok
        first, second = (engine.part_states() for engine in engines)
        for a, b in zip(first, second):
            for field in ("position_m", "quaternion_xyzw", "linear_m_s", "angular_rad_s"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    finally:
        for engine in engines:
            engine.close()


def test_the_warm_ups_compile_the_signatures_a_real_engine_step_uses():
    """The engine warms the compiled calls up when it is made; its steps, rollbacks and outputs must find
    every one compiled (another argument type would compile a second specialization inside a step)."""
    kernels = (bullet_direct.read_rows, bullet_direct.write_rows, bullet_direct.read_states, bullet_direct.write_states,
               step_kernel.read_project_write)
    bullet_direct.warm_up()
    step_kernel.warm_up()
    before = [list(kernel.signatures) for kernel in kernels]
    for scene in ("peg_in_hole", "mechanism"):
        engine = BulletEngine(load_scene(SCENES / f"{scene}.yaml"))
        engine.step(3)
        engine.part_outputs()
        engine.set_state(engine.get_state())
        engine.step(2)
        engine.close()
    assert [list(kernel.signatures) for kernel in kernels] == before
    assert all(len(signatures) == 1 for signatures in before), before


def test_a_held_spring_on_a_real_engine_uses_the_compiled_law_s_warmed_up_signature():
    """The physics evaluates the hand spring at every step with ``follower_kernel.spring_wrench``; the arrays the
    engine gives must match the signature the warm-up compiled (another would compile inside a step)."""
    from virdas_ros.core.coupling import HandSpring
    from virdas_ros.core.stiffness import follower_kernel
    from virdas_ros.physics.hand_input import HandInput

    engine = BulletEngine(load_scene(SCENES / "peg_in_hole.yaml"))
    try:
        held = HandInput(engine, wrench_timeout_s=0.2, spring_timeout_s=1.0, spring_extrapolate=True,
                         geometric_stiffness=(100.0, 1.0), geometric_time_constant_s=0.05)
        before = list(follower_kernel.spring_wrench.signatures)
        target_m = engine.com2world("peg")[:3, 3] + np.array([0.0, 0.0, 0.02])
        held.spring_seen = True
        held.take_spring(HandSpring.validated("peg", 0.0, target_m, [0.0, 0.0, 0.0, 1.0], 50.0, 0.01, 1.5, 1e-4,
                                              [0.0, 0.0, 0.1], [0.0, 0.0, 0.0], [0.0, 0.0, 0.3]))
        for _ in range(200):
            held.apply(0.0)
            engine.step(1)
        assert engine.com2world("peg")[2, 3] > target_m[2] - 0.02 + 0.005  # pulled up toward the target
        assert list(follower_kernel.spring_wrench.signatures) == before and len(before) == 1, before
    finally:
        engine.close()
