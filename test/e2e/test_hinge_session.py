"""The hinge-door recording: the hand swings the door 60 degrees about its post, in its revolute joint."""

import math
from pathlib import Path

from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "hinge_slider.yaml"
BAG = REPOSITORY / "bags" / "hinge_door.mcap"
POST_AXIS_XY_M = (-0.08, 0.02)


def test_the_door_swings_with_the_hand_about_the_post(ros_graph, tmp_path):
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, record=tmp_path / "session.mcap",
                                       experience_table=tmp_path / "experience.json"), ros_graph.context)
    try:
        start = graph.nodes["physics"].engine.part2world("door")[:3, 3].copy()
        graph.run()
        joints = {n: j.type for n, j in graph.nodes["physics"].engine.joints.items()}
    finally:
        graph.close()
    assert joints["post__door"] == "revolute"
    # Where the door was when the hand let go (the joint has no friction: it swings on after).
    session = read_session(tmp_path / "session.mcap")
    release_s = next(e.time_s for e in session.events if e.kind == "ungrasped")
    end = session.pose_at(release_s)["door"][0]

    def angle_deg(point):
        return math.degrees(math.atan2(point[1] - POST_AXIS_XY_M[1], point[0] - POST_AXIS_XY_M[0]))

    swung_deg = angle_deg(end) - angle_deg(start)
    # The hand swung (and turned) 60 degrees; the spring evaluated in the physics keeps the door with it.
    assert 57.0 < swung_deg < 63.0, swung_deg
    # It stayed on its hinge: same distance from the post's axis, same height.
    assert abs(math.dist(end[:2], POST_AXIS_XY_M) - math.dist(start[:2], POST_AXIS_XY_M)) < 1e-4
    assert abs(end[2] - start[2]) < 1e-4
