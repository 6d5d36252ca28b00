"""The reference engine behind the physics engine interface: scenes without contacts, joints, state, node selection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml
from scipy.special import ellipk

from virdas_ros.core.errors import InputError, PhysicsError
from virdas_ros.core.joint_motion import JointDef
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.factory import make_engine
from virdas_ros.physics.reference_engine import ReferenceEngine, contact_needs
from virdas_ros.physics.scene_loader import load_scene

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"
PIVOT = [0.0, 0.0, 1.0]


def pendulum_parts(theta0_rad: float = 0.3, length_m: float = 0.4) -> list[dict]:
    position = [float(length_m * np.sin(theta0_rad)), 0.0, float(PIVOT[2] - length_m * np.cos(theta0_rad))]
    return [
        {"name": "frame", "extents": [0.1, 0.1, 0.1], "fixed": True, "collision": "none", "pose": {"position": PIVOT}},
        {"name": "bob", "extents": [0.04, 0.03, 0.02], "mass_kg": 0.5, "collision": "none", "pose": {"position": position}},
    ]


HINGE = {"name": "hinge", "type": "revolute", "parent": "frame", "child": "bob", "axis_point": PIVOT,
         "axis_direction": [0.0, 1.0, 0.0]}


def pendulum_engine(scene_builder, theta0_rad: float = 0.3, **options) -> ReferenceEngine:
    scene = scene_builder(pendulum_parts(theta0_rad), gravity_m_s2=[0.0, 0.0, -9.81], joints=[HINGE])
    return ReferenceEngine(scene, **options)


def test_a_contact_free_pendulum_swings_with_the_exact_period(scene_builder):
    theta0 = 0.3
    engine = pendulum_engine(scene_builder, theta0)
    assert engine.contacts().records == () and set(engine.joints) == {"hinge"}
    bob = engine.scene.part("bob")
    lever = np.linalg.norm(engine.com2world("bob")[:3, 3] - PIVOT)
    pivot_inertia = bob.inertia_kg_m2[1, 1] + bob.mass_kg * lever ** 2
    period = 4.0 * np.sqrt(pivot_inertia / (bob.mass_kg * 9.81 * lever)) * ellipk(np.sin(theta0 / 2) ** 2)
    xs, times = [], []
    while engine.time < 0.55 * period:
        result = engine.step(1)
        assert result.ok and result.joint_error_m < 1e-9
        xs.append(engine.com2world("bob")[0, 3])
        times.append(engine.time)
    # the bob is at the far side at half a period
    assert times[int(np.argmin(xs))] == pytest.approx(0.5 * period, abs=2e-3)
    translation_m, rotation_rad = engine.joint_errors()["hinge"]
    assert translation_m < 1e-9 and rotation_rad < 1e-9


def test_state_round_trip_and_part_frames(scene_builder):
    engine = pendulum_engine(scene_builder)
    snapshot = engine.get_state()
    assert snapshot.names == ("frame", "bob")
    engine.step(50)
    moved = engine.com2world("bob")
    engine.set_state(snapshot)
    assert engine.time == pytest.approx(0.0, abs=1e-15)
    assert np.allclose(engine.get_state().positions_m, snapshot.positions_m, atol=1e-15)
    engine.step(50)
    assert np.allclose(engine.com2world("bob"), moved, atol=1e-12)  # deterministic
    part2world = engine.part2world("bob")
    com_part = engine.scene.part("bob").com_part_m
    assert np.allclose(part2world[:3, :3] @ com_part + part2world[:3, 3], engine.com2world("bob")[:3, 3])
    states = {s.name: s for s in engine.part_states()}
    assert states["frame"].fixed and states["bob"].constrained and not states["bob"].fixed


def test_set_joints_adds_changes_ranges_and_removes(scene_builder):
    engine = pendulum_engine(scene_builder)
    hinge = engine.joints["hinge"]
    limited = JointDef.make("hinge", "revolute", "frame", "bob", axis_point_m=PIVOT, axis_direction=[0, 1, 0],
                            rotation_range_rad=(-0.1, 0.1))
    changes = engine.set_joints([limited])
    assert changes.changed == ("hinge",) and not changes.added and not changes.removed
    engine.step(400)
    assert abs(engine.joint_coordinates("hinge")["rotation_rad"]) <= 0.1 + 1e-6
    changes = engine.set_joints([])
    assert changes.removed == ("hinge",) and engine.joints == {}
    engine.step(100)  # free fall now
    assert engine.part_states()[1].linear_m_s[2] < -0.5
    assert engine.set_joints([hinge]).added == ("hinge",)


def test_wrenches_drive_the_free_motion_only(scene_builder):
    scene = scene_builder(pendulum_parts(0.0), joints=[{**HINGE, "type": "prismatic", "axis_direction": [1.0, 0.0, 0.0]}])
    engine = ReferenceEngine(scene)
    for _ in range(200):
        engine.apply_wrench("bob", [1.0, 0.5, 0.3], [0.01, 0.02, 0.0])
        assert engine.step().ok
    state = engine.part_states()[1]
    assert state.linear_m_s[0] == pytest.approx(0.2 / 0.5, rel=1e-6)  # F t / m along the slide
    assert np.allclose(state.linear_m_s[1:], 0.0, atol=1e-9) and np.allclose(state.angular_rad_s, 0.0, atol=1e-9)


def test_geometric_mode_moves_within_the_joint_as_the_bullet_engine_does(scene_builder):
    scene = scene_builder(pendulum_parts(0.0), gravity_m_s2=[0.0, 0.0, -9.81], joints=[HINGE])
    coordinates = []
    for engine in (ReferenceEngine(scene, mode="geometric"), BulletEngine(scene, mode="geometric", joint_design="projection")):
        engine.command_displacement("bob", [0.01, 0.02, 0.03], [0.0, 0.1, 0.2])
        engine.step()
        translation_m, rotation_rad = engine.joint_errors()["hinge"]
        assert translation_m < 1e-8 and rotation_rad < 1e-8
        coordinates.append(engine.joint_coordinates("hinge")["rotation_rad"])
        engine.close()
    assert abs(coordinates[0]) > 0.01
    assert coordinates[0] == pytest.approx(coordinates[1], abs=1e-6)


def test_an_exploding_step_is_rolled_back(scene_builder):
    engine = pendulum_engine(scene_builder)
    engine.step(5)
    before = engine.get_state()
    engine.apply_wrench("bob", [1e7, 0.0, 0.0], [0.0, 0.0, 0.0])
    result = engine.step(3)
    assert result.rolled_back and not result.ok and result.parts == ("bob",) and "exploding" in result.message
    assert np.allclose(engine.get_state().positions_m, before.positions_m)


def test_scenes_that_need_contacts_are_refused_unless_ignored():
    scene = load_scene(SCENES_DIR / "mechanism.yaml")
    assert contact_needs(scene)
    with pytest.raises(PhysicsError, match="needs contacts.*ground plane"):
        ReferenceEngine(scene)
    engine = ReferenceEngine(scene, contacts="ignore")
    assert len(engine.joints) == 8
    for _ in range(20):
        engine.apply_wrench("arm", [0.0, 2.0, 0.0], [0.0, 0.0, 0.05])
        assert engine.step().ok
    worst = max(max(e) for e in engine.joint_errors().values())
    assert worst < 1e-7


def test_bad_input_is_rejected(scene_builder):
    engine = pendulum_engine(scene_builder)
    with pytest.raises(PhysicsError, match="unknown part 'ghost'"):
        engine.apply_wrench("ghost", [0, 0, 0], [0, 0, 0])
    with pytest.raises(PhysicsError, match="non-finite"):
        engine.apply_wrench("bob", [np.nan, 0, 0], [0, 0, 0])
    with pytest.raises(PhysicsError, match="positive number of steps"):
        engine.step(0)
    with pytest.raises(PhysicsError, match="both 'frame' and 'world' are fixed|both 'world' and 'frame' are fixed"):
        engine.set_joints([JointDef.make("bad", "fixed", "world", "frame")])
    assert set(engine.joints) == {"hinge"}
    with pytest.raises(PhysicsError, match="contacts 'sometimes'"):
        pendulum_engine(scene_builder, contacts="sometimes")


def test_make_engine_selects_the_engine(scene_builder):
    scene = scene_builder(pendulum_parts(), joints=[HINGE])
    assert isinstance(make_engine(scene, engine="reference"), ReferenceEngine)
    bullet = make_engine(scene)
    assert isinstance(bullet, BulletEngine)
    bullet.close()
    with pytest.raises(PhysicsError, match="engine 'ode'"):
        make_engine(scene, engine="ode")


def write_scene_file(folder: Path) -> Path:
    parts = pendulum_parts()
    for part in parts:
        trimesh.creation.box(extents=part.pop("extents")).export(str(folder / f"{part['name']}.obj"))
        part["mesh"] = f"{part['name']}.obj"
    data = {"format": "virdas-scene/1", "name": "pendulum", "units": "m", "ground": False,
            "gravity_m_s2": [0.0, 0.0, -9.81], "parts": parts, "joints": [HINGE]}
    path = folder / "pendulum.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_the_physics_node_runs_the_reference_engine(ros_graph, tmp_path):
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from virdas_msgs.msg import PartStateArray
    from virdas_ros.nodes.physics import PhysicsNode
    from virdas_ros.ros.conversions import seconds_to_time as _stamp
    from virdas_ros.ros.topics import CLOCK, PART_STATES, STREAM_QOS

    path = write_scene_file(tmp_path)

    def node(**parameters):
        overrides = [Parameter("scene", value=str(path))] + [Parameter(k, value=v) for k, v in parameters.items()]
        return ros_graph.add_node(PhysicsNode(context=ros_graph.context, parameter_overrides=overrides))

    with pytest.raises(InputError, match="parameter engine must be one of bullet, reference"):
        node(engine="ode")
    physics = node(engine="reference", use_clock_lockstep=True)
    assert isinstance(physics.engine, ReferenceEngine)
    helper = ros_graph.create_node("helper")
    states = []
    helper.create_subscription(PartStateArray, PART_STATES, states.append, STREAM_QOS)
    clock = helper.create_publisher(Clock, CLOCK, 10)
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0)
    clock.publish(Clock(clock=_stamp(0.05)))
    assert ros_graph.spin_until(lambda: states, 5.0)
    assert physics.engine.time == pytest.approx(0.05)
    assert [p.name for p in states[-1].parts] == ["frame", "bob"]


@pytest.mark.parametrize("path", ["compiled", "dense", "sparse"])
def test_the_batched_projection_equals_the_joint_by_joint_specification(rng, monkeypatch, path):
    """Design B's batched ProjectionSolver against LoopProjectionSolver, limits included, on all eight joint
    types: its numba kernel (the default), its dense numpy path and its sparse numpy path."""
    from scipy.spatial.transform import Rotation

    from virdas_ros.physics import projection
    from virdas_ros.physics.projection import ProjectionSolver
    from virdas_ros.testing.projection_oracle import LoopProjectionSolver

    if path == "sparse":
        monkeypatch.setattr(projection, "SPARSE_ROWS", 0)

    engine = BulletEngine(load_scene(SCENES_DIR / "mechanism.yaml"), joint_design="projection")
    records = list(engine._joints.values())
    dynamic = engine._dynamic
    limited_rows = 0
    batched, loop = ProjectionSolver(compiled=path == "compiled"), LoopProjectionSolver()
    for trial in range(12):
        states = engine._states.copy()
        states.positions[dynamic] += rng.normal(size=(len(dynamic), 3)) * 0.03
        turn = Rotation.from_rotvec(rng.normal(size=(len(dynamic), 3)) * 1.0).as_matrix()
        states.rotations[dynamic] = turn @ states.rotations[dynamic]
        states.linear[dynamic] = rng.normal(size=(len(dynamic), 3))
        states.angular[dynamic] = rng.normal(size=(len(dynamic), 3)) * 5
        limited_rows += int(np.sum(loop._rows(records, states, engine.bodies, None).is_limit))
        a, b = states.copy(), states.copy()
        report_a = loop.project(records, a, engine.bodies, 1e-3, measure=True)
        report_b = batched.project(records, b, engine.bodies, 1e-3, measure=True)
        for x, y in ((a.positions, b.positions), (a.rotations, b.rotations), (a.linear, b.linear), (a.angular, b.angular)):
            assert np.allclose(x, y, atol=1e-10, rtol=1e-9)
        assert report_b.before_m == pytest.approx(report_a.before_m, rel=1e-9)
        assert report_b.after_rad == pytest.approx(report_a.after_rad, rel=1e-6, abs=1e-12)
        mobile = {dynamic[trial % len(dynamic)]}
        a, b = states.copy(), states.copy()
        loop.project(records, a, engine.bodies, 1e-3, velocities=False, mobile=mobile)
        batched.project(records, b, engine.bodies, 1e-3, velocities=False, mobile=mobile)
        # rows of joints that do not touch the mobile part are zero: the regularized solve is ill-conditioned
        # and rank-deficient (8 rows on the 6 DOF of one part): LU factorizations differ at this level
        assert np.allclose(a.positions, b.positions, atol=1e-5) and np.allclose(a.rotations, b.rotations, atol=1e-4)
    assert limited_rows > 0, "no range limit was exercised"
    engine.close()
