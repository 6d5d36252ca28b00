"""Joint ranges in live sessions: the hand drives the hinge door past 90 degrees and the slider past its stroke.

scenes/hinge_slider.yaml declares the door's hinge at +-90 degrees and the slider's stroke at
+-50 mm under `joints:`. The constraint manager derives the same joints from the relations; its
specs must carry those ranges and the physics must hold them while the hand pulls beyond.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from virdas_ros.bag.importer import write_session
from virdas_ros.core.grasp import GraspDetector, SyntheticGlove
from virdas_ros.core.trajectory import WaypointMotion, sample_motion
from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session
from virdas_ros.ros.topics import JOINT_SPECS

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "hinge_slider.yaml"
POST_AXIS_XY_M = np.array([-0.08, 0.02])
DOOR_CENTRE_M = (-0.045, 0.02, 0.04)
SLIDER_CENTRE_M = (0.03, -0.03, 0.028)
DOOR_LIMIT_DEG = math.degrees(1.5708)
SLIDER_STROKE_M = 0.05
SESSION_START_S = 1_735_689_600.0
# The hand pulls on past the door's stop, and the stop's reaction loads the pin across its axis: at
# the constraint manager's default 5 N the insert would be pulled free (the release rule,
# docs/assembly-schema.md) and the door would leave its hinge. The door's session is about the stop.
RELEASE_FORCE_N = 1000.0


def door_motion() -> WaypointMotion:
    """The hand at the door's centre swings on to 130 degrees about the post (40 past the stop) and holds there."""
    angles = range(0, 140, 10)
    radius_m = float(np.linalg.norm(np.array(DOOR_CENTRE_M[:2]) - POST_AXIS_XY_M))
    return WaypointMotion(
        waypoints_m=tuple((POST_AXIS_XY_M[0] + radius_m * math.cos(math.radians(a)),
                           POST_AXIS_XY_M[1] + radius_m * math.sin(math.radians(a)), DOOR_CENTRE_M[2]) for a in angles),
        move_s=(0.3,) * (len(angles) - 1), hold_s=0.0, start_s=1.0, total_duration_s=6.5,
        yaw_rad=tuple(math.radians(a) for a in angles))


def slider_motion() -> WaypointMotion:
    """The hand at the slider's centre pushes it 80 mm along +x (30 mm past the end of its stroke) and holds."""
    x, y, z = SLIDER_CENTRE_M
    return WaypointMotion(waypoints_m=((x, y, z), (x + 0.08, y, z)), move_s=(2.5,), hold_s=0.0, start_s=1.0,
                          total_duration_s=5.5)


def make_bag(path: Path, motion: WaypointMotion, release_s: float) -> None:
    trajectory = sample_motion(motion, 100.0)
    glove = SyntheticGlove(grasp_time_s=0.6, release_time_s=release_s, total_duration_s=motion.duration_s)
    positions_rad = np.array([glove.positions_at(float(t)) for t in trajectory.times_s])
    write_session(path, trajectory, (trajectory.times_s, glove.joint_names, positions_rad),
                  time_offset_s=SESSION_START_S, detector=GraspDetector(), overwrite=True)


def recorded_joint_specs(path: Path) -> list:
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [message for _, _, _, message in reader.iter_decoded_messages(topics=[JOINT_SPECS])]


def run_session(ros_graph, tmp_path: Path, motion: WaypointMotion, release_s: float, joint_design: str,
                manager: dict | None = None):
    bag = tmp_path / "hand.mcap"
    make_bag(bag, motion, release_s)
    recording = tmp_path / "session.mcap"
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=bag, record=recording, experience_table=tmp_path / "experience.json",
                                       extra_parameters={"physics": {"joint_design": joint_design},
                                                         "constraint_manager": manager or {}}),
                         ros_graph.context)
    try:
        graph.run()
        engine_joints = dict(graph.nodes["physics"].engine.joints)
    finally:
        graph.close()
    session = read_session(recording)
    release_at_s = next(e.time_s for e in session.events if e.kind == "ungrasped")
    grasp_at_s = next(e.time_s for e in session.events if e.kind == "grasped")
    return session, recorded_joint_specs(recording), engine_joints, grasp_at_s, release_at_s


def spec_named(specs, name):
    return [joint for message in specs for joint in message.joints if joint.name == name]


# The default joint design. The chain design's ranges are PyBullet joint limits on light links held to
# the parts by fixed constraints: soft under load (test/physics/test_joints.py allows it 0.02 rad).
@pytest.mark.parametrize("joint_design", ["projection"])
def test_the_door_stops_at_its_90_degree_stop_and_the_specs_carry_the_scenes_range(ros_graph, tmp_path, joint_design):
    session, specs, engine_joints, grasp_s, release_s = run_session(ros_graph, tmp_path, door_motion(), 6.0, joint_design,
                                                                    {"release_force_n": RELEASE_FORCE_N})
    door_specs = spec_named(specs, "post__door")
    assert door_specs, "no joint spec for the door was recorded"
    for spec in door_specs:
        assert spec.type == "revolute"
        assert spec.rotation_lower_rad == pytest.approx(-1.5708, abs=1e-4)
        assert spec.rotation_upper_rad == pytest.approx(1.5708, abs=1e-4)
    assert engine_joints["post__door"].rotation_range_rad == pytest.approx((-1.5708, 1.5708), abs=1e-4)

    held = (session.part_time_s >= grasp_s) & (session.part_time_s <= release_s)
    start_xy = session.part_positions_m["door"][0][:2]
    start_deg = math.degrees(math.atan2(*(start_xy - POST_AXIS_XY_M)[::-1]))
    xy = session.part_positions_m["door"][held][:, :2] - POST_AXIS_XY_M
    swung_deg = np.degrees(np.unwrap(np.arctan2(xy[:, 1], xy[:, 0]))) - start_deg
    yaw_deg = np.degrees(np.unwrap(Rotation.from_quat(session.part_quaternions_xyzw["door"][held]).as_euler("xyz")[:, 2]))
    hand_xy = session.hand_positions_m[(session.hand_time_s >= grasp_s) & (session.hand_time_s <= release_s)][:, :2]
    hand_deg = np.degrees(np.arctan2(hand_xy[:, 1] - POST_AXIS_XY_M[1], hand_xy[:, 0] - POST_AXIS_XY_M[0]))
    assert hand_deg.max() > 125.0  # the hand went 35 degrees past the stop
    # The door stops at the stop: never more than 1 degree past it, and there (within 1 degree) while the hand pulls on.
    print(f"FIGURE door {joint_design}: max {swung_deg.max():.3f} deg, end {swung_deg[-1]:.3f} deg, "
          f"hand max {hand_deg.max():.1f} deg")
    assert swung_deg.max() < DOOR_LIMIT_DEG + 1.0, swung_deg.max()
    assert abs(swung_deg[-1] - DOOR_LIMIT_DEG) < 1.0, swung_deg[-1]
    assert yaw_deg.max() - yaw_deg[0] < DOOR_LIMIT_DEG + 1.0


@pytest.mark.parametrize("joint_design", ["projection"])
def test_the_slider_stops_at_the_end_of_its_stroke_and_the_specs_carry_the_scenes_range(ros_graph, tmp_path, joint_design):
    session, specs, engine_joints, grasp_s, release_s = run_session(ros_graph, tmp_path, slider_motion(), 5.0, joint_design)
    slider_specs = spec_named(specs, "rail__slider")
    assert slider_specs, "no joint spec for the slider was recorded"
    for spec in slider_specs:
        assert spec.type == "prismatic"
        assert spec.translation_lower_m == pytest.approx(-SLIDER_STROKE_M, abs=1e-6)
        assert spec.translation_upper_m == pytest.approx(SLIDER_STROKE_M, abs=1e-6)
    assert engine_joints["rail__slider"].translation_range_m == pytest.approx((-SLIDER_STROKE_M, SLIDER_STROKE_M), abs=1e-6)

    held = (session.part_time_s >= grasp_s) & (session.part_time_s <= release_s)
    travel_m = session.part_positions_m["slider"][held][:, 0] - SLIDER_CENTRE_M[0]
    hand_x = session.hand_positions_m[(session.hand_time_s >= grasp_s) & (session.hand_time_s <= release_s)][:, 0]
    assert hand_x.max() - SLIDER_CENTRE_M[0] > 0.075  # the hand went 25 mm past the end of the stroke
    print(f"FIGURE slider {joint_design}: max {travel_m.max() * 1e3:.3f} mm, end {travel_m[-1] * 1e3:.3f} mm")
    assert travel_m.max() < SLIDER_STROKE_M + 0.001, travel_m.max()
    assert abs(travel_m[-1] - SLIDER_STROKE_M) < 0.001, travel_m[-1]
