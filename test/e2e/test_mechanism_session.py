"""The 8-joint mechanism recording: the hand drives the slider 40 mm along its prismatic joint.

The scene is pre-assembled: every relation is captured at the start and all eight joints form
then; the slider is grasped at its centre, driven 0.04 m along +x (its joint's free motion) and
released. The other parts are not touched: their joints must hold them where they are, except
the knob, which swings on its spherical joint under gravity (it starts with its centre beside
the socket) and must stay in the socket.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "mechanism.yaml"
BAG = REPOSITORY / "bags" / "mechanism.mcap"
JOINTS = {"base__column": "fixed", "column__arm": "revolute", "arm__knob": "spherical", "rail__slider": "prismatic",
          "sleeve__shaft": "cylindrical", "base__puck": "planar", "base__roller": "cylinder_plane",
          "base__ball": "sphere_plane"}
COMMANDED_M = 0.04  # the hand's path in bags/mechanism.mcap (tools/make_bags.py), along +x
ARM_SOCKET_M = (0.055, 0.0, 0.0)  # the socket in the arm's frame, the ball's centre in the knob's
KNOB_BALL_M = (-0.009, 0.0, 0.0)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from virdas_ros.testing.ros_harness import ros_graph

    tmp_path = tmp_path_factory.mktemp("mechanism")
    record = tmp_path / "session.mcap"
    worst = {}  # joint -> the largest (translation [m], rotation [rad]) violation seen while running
    with ros_graph() as graph_context:
        graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, record=record,
                                           experience_table=tmp_path / "experience.json"), graph_context.context)
        engine = graph.nodes["physics"].engine

        def sample(*_) -> None:
            for name, (error_m, error_rad) in engine.joint_errors().items():
                previous = worst.get(name, (0.0, 0.0))
                worst[name] = (max(previous[0], error_m), max(previous[1], error_rad))

        try:
            graph.run(progress=sample)
            sample()
            joints = {name: joint.type for name, joint in engine.joints.items()}
            slider_coordinates = engine.joint_coordinates("rail__slider")
            slider_end_x = engine.part2world("slider")[0, 3]
        finally:
            graph.close()
    return read_session(record), joints, worst, slider_coordinates, slider_end_x


def test_every_joint_forms_at_the_start_and_nothing_is_captured_released_or_rolled_back_later(session):
    data, joints, _, _, _ = session
    assert joints == JOINTS
    formed = [e for e in data.events if e.kind == "joint_formed"]
    assert sorted(e.joint_type for e in formed) == sorted(JOINTS.values())
    grasp = next(e for e in data.events if e.kind == "grasped")
    assert all(e.time_s < grasp.time_s for e in data.events if e.kind in ("captured", "joint_formed"))
    # Infinite planes and axes, but a pre-assembled scene and a slide inside the rail's length:
    # no relation is captured or released on the way, so the features need no capture_radius here.
    for kind in ("released", "joint_changed", "joint_removed", "rollback", "conflict"):
        assert not [e for e in data.events if e.kind == kind], kind


def test_the_slider_is_grasped_once_and_released_when_the_glove_opens(session):
    data = session[0]
    grasps = [e for e in data.events if e.kind in ("grasped", "ungrasped")]
    assert [(e.kind, e.parts) for e in grasps] == [("grasped", ["slider"]), ("ungrasped", ["slider"])]
    assert "glove opened" in grasps[1].message


def test_the_slider_moves_along_its_joint_by_the_commanded_amount(session):
    data, _, _, slider_coordinates, slider_end_x = session
    grasp = next(e for e in data.events if e.kind == "grasped")
    release = next(e for e in data.events if e.kind == "ungrasped")
    (start, start_q), (end, end_q) = data.pose_at(grasp.time_s)["slider"], data.pose_at(release.time_s)["slider"]
    moved = end - start
    # Commanded 40 mm (the hand stops 0.6 s before the release); the spring overshoots to 40.3 to
    # 40.5 mm and settles back: 40.00 mm at the release in five runs here at load 4 to 10 (39.7 with
    # an experience table carried over from earlier sessions). Bound: 2 mm either way.
    assert abs(moved[0] - COMMANDED_M) < 0.002, moved
    # Along the joint only: off-axis drift 2e-11 m and no rotation measured (bounds 1 um, 1e-4 deg).
    assert np.all(np.abs(moved[1:]) < 1e-6), moved
    assert math.degrees((Rotation.from_quat(end_q) * Rotation.from_quat(start_q).inv()).magnitude()) < 1e-4
    # The engine's own joint coordinate agrees with the recorded pose at the end.
    assert slider_coordinates["translation_m"] == pytest.approx(slider_end_x - start[0], abs=1e-6)


def test_the_other_joints_hold_the_parts_they_join(session):
    data, _, worst, _, _ = session
    for name, positions in data.part_positions_m.items():
        if name in ("slider", "knob"):
            continue
        quaternions = data.part_quaternions_xyzw[name]
        drift_m = np.abs(positions - positions[0]).max()
        turn_deg = np.degrees((Rotation.from_quat(quaternions) * Rotation.from_quat(quaternions[0]).inv()).magnitude()).max()
        # Nothing drives them: measured at most 1e-12 m and 0 degrees; bounds 1 um and 1e-3 degrees.
        assert drift_m < 1e-6 and turn_deg < 1e-3, (name, drift_m, turn_deg)
    # The knob swings on its ball joint (it really moves) and its ball stays in the arm's socket:
    # measured gap 3e-9 m, bound 10 um.
    socket = data.part_positions_m["arm"] + Rotation.from_quat(data.part_quaternions_xyzw["arm"]).apply(ARM_SOCKET_M)
    ball = data.part_positions_m["knob"] + Rotation.from_quat(data.part_quaternions_xyzw["knob"]).apply(KNOB_BALL_M)
    assert np.abs(data.part_positions_m["knob"] - data.part_positions_m["knob"][0]).max() > 0.005
    assert np.linalg.norm(socket - ball, axis=1).max() < 1e-5
    # The engine's own violation of every joint, sampled every 0.2 s of the run: at most 3e-9 m and
    # 1.3e-12 rad measured; bounds 10 um and 1e-4 rad.
    assert set(worst) == set(JOINTS)
    for name, (error_m, error_rad) in worst.items():
        assert error_m < 1e-5 and error_rad < 1e-4, (name, error_m, error_rad)
