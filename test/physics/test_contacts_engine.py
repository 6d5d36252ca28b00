"""Contact records from PyBullet contacts: a box resting on a box, crossed edges, appearance and removal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from virdas_ros.core.contacts import TYPE_EDGE_EDGE, TYPE_VERTEX_FACE
from virdas_ros.physics.engine import BulletEngine


def quaternion_about(axis, angle_rad):
    q = trimesh.transformations.quaternion_about_axis(angle_rad, axis)  # wxyz
    return [float(q[1]), float(q[2]), float(q[3]), float(q[0])]


def test_box_resting_on_a_box_gives_four_vertex_face_records(scene_builder):
    scene = scene_builder([
        {"name": "table", "extents": [0.4, 0.4, 0.04], "fixed": True, "collision": "box"},
        {"name": "box", "extents": [0.1, 0.1, 0.1], "mass_kg": 0.5, "collision": "box",
         "pose": {"position": [0.03, 0.02, 0.0701]}, "restitution": 0.5, "friction": 0.6},
    ], gravity_m_s2=[0.0, 0.0, -9.81])
    engine = BulletEngine(scene)
    engine.step(200)
    contacts = engine.contacts()
    records = contacts.records
    assert len(records) == 4
    for record in records:
        assert record.type == TYPE_VERTEX_FACE and record.exact
        assert (record.master, record.slave) == ("box", "table")
        assert np.allclose(record.normal, [0, 0, 1], atol=1e-6)
        assert record.position_m[2] == pytest.approx(0.02, abs=1e-3)
        assert record.friction_model == 2 and record.friction_coefficient == pytest.approx(0.6 * 0.5)
    corners = sorted((r.position_m[0], r.position_m[1]) for r in records)
    np.testing.assert_allclose(corners, [(-0.02, -0.03), (-0.02, 0.07), (0.08, -0.03), (0.08, 0.07)], rtol=0,
                               atol=5e-4)  # 0.5 mm
    ids = {r.id for r in records}
    engine.step(10)
    again = engine.contacts()
    assert {r.id for r in again.records} == ids and not again.changed  # stable while resting
    engine.close()


def test_crossed_bars_give_an_edge_edge_record(scene_builder):
    half_diagonal = 0.02 / np.sqrt(2.0)
    scene = scene_builder([
        {"name": "lower", "extents": [0.3, 0.02, 0.02], "fixed": True, "collision": "box",
         "pose": {"position": [0.0, 0.0, 0.1], "orientation": quaternion_about([1, 0, 0], np.pi / 4)}},
        {"name": "upper", "extents": [0.02, 0.3, 0.02], "mass_kg": 0.1, "collision": "box",
         "pose": {"position": [0.05, 0.03, 0.1 + 2 * half_diagonal - 1e-5],
                  "orientation": quaternion_about([0, 1, 0], np.pi / 4)}},
    ])
    engine = BulletEngine(scene)
    records = engine.contacts(refresh=True).records
    edge_edge = [r for r in records if r.type == TYPE_EDGE_EDGE]
    assert edge_edge, [(r.type, r.exact) for r in records]
    record = edge_edge[0]
    assert {record.master, record.slave} == {"lower", "upper"}
    assert np.allclose(record.position_m, [0.05, 0.0, 0.1 + half_diagonal], atol=5e-4)
    assert np.allclose(record.normal, np.cross(record.edge_master, record.edge_slave), atol=1e-9)
    assert abs(record.normal[2]) > 0.99
    engine.close()


def test_contacts_appear_and_disappear(scene_builder):
    scene = scene_builder([
        {"name": "table", "extents": [0.4, 0.4, 0.04], "fixed": True, "collision": "box"},
        {"name": "box", "extents": [0.1, 0.1, 0.1], "mass_kg": 0.5, "collision": "box",
         "pose": {"position": [0.0, 0.0, 0.0701]}},
    ], gravity_m_s2=[0.0, 0.0, -9.81])
    engine = BulletEngine(scene)
    engine.step(50)
    first = engine.contacts()
    assert first.added and len(first.records) == 4
    for _ in range(100):
        engine.apply_wrench("box", [0, 0, 15.0], [0, 0, 0])
        engine.step()
    gone = engine.contacts()
    assert not gone.records and gone.removed == {r.id for r in first.records}
    engine.close()


def test_joint_mated_parts_make_no_contacts(scene_builder):
    from virdas_ros.core.joint_motion import JointDef

    scene = scene_builder([
        {"name": "table", "extents": [0.4, 0.4, 0.04], "fixed": True, "collision": "box"},
        {"name": "box", "extents": [0.1, 0.1, 0.1], "mass_kg": 0.5, "collision": "box",
         "pose": {"position": [0.0, 0.0, 0.0699]}},
    ], gravity_m_s2=[0.0, 0.0, -9.81])
    engine = BulletEngine(scene)
    engine.add_joint(JointDef.make("table__box", "planar", "table", "box", plane_point_m=[0, 0, 0.02], plane_normal=[0, 0, 1]))
    engine.step(50)
    assert engine.contacts().records == ()
    engine.close()


def test_a_peg_lying_on_the_ground_does_not_roll_ever_faster():
    """Bullet alone lets a round part lying on a plane gain energy: set rolling on its side at 2 rad/s, the
    peg reached 22 rad/s within 6 s (1 ms step). The default rolling resistance (1e-4 m) keeps it finite."""
    from scipy.spatial.transform import Rotation

    from virdas_ros.physics.scene_loader import load_scene

    engine = BulletEngine(load_scene(Path(__file__).resolve().parents[2] / "scenes" / "peg_in_hole.yaml"))
    state = engine.get_state()
    i = state.names.index("peg")
    positions, quaternions, angular = state.positions_m.copy(), state.quaternions_xyzw.copy(), state.angular_rad_s.copy()
    positions[i] = [0.1, 0.0, 0.0052]  # lying, 0.2 mm above the ground
    quaternions[i] = (Rotation.from_euler("x", 90, degrees=True) * Rotation.from_quat(quaternions[i])).as_quat()
    angular[i] = [0.0, 2.0, 0.0]  # rolling about its own axis (now along y)... and a wobble from the contact
    engine.set_state(type(state)(0.0, state.names, positions, quaternions, state.linear_m_s, angular))
    peak_rad_s = 0.0
    for _ in range(10):
        result = engine.step(600)
        assert not result.rolled_back, result.message
        peak_rad_s = max(peak_rad_s, float(np.linalg.norm(engine.get_state().angular_rad_s[i])))
    assert peak_rad_s < 3.0  # never much faster than it was set rolling (the 0.2 mm drop adds a little)
    assert np.linalg.norm(engine.get_state().angular_rad_s[i]) < 0.05  # and it comes to rest
