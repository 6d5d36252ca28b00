"""End to end: the scene imported from STEP (scenes/peg_in_block.yaml) runs the peg session to a seated peg.

Same checks as the hand-made scene's session (test_assembly_session.py): the peg ends on the
hole's axis with its end on the hole's bottom, the suggested insert then the suggested seat are
captured, and the joints form in that order (cylindrical, then revolute).
"""

from pathlib import Path

import numpy as np
import pytest

from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_block.yaml"
BAG = REPOSITORY / "bags" / "peg_in_block.mcap"
SEATED_PEG_POSITION_M = np.array([0.0, 0.0, 0.025])  # the peg's centre 15 mm above the hole's bottom
POSITION_TOLERANCE_M = 1.0e-3
AXIS_TOLERANCE_RAD = np.radians(1.0)
INSERT = "insert__block_hole1__peg_pin1"
SEAT = "mate__block_plane7__peg_plane2"


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from virdas_ros.testing.ros_harness import ros_graph

    tmp_path = tmp_path_factory.mktemp("e2e_step")
    record = tmp_path / "session.mcap"
    with ros_graph() as ros:
        graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, record=record,
                                           experience_table=tmp_path / "experience.json"), ros.context)
        try:
            graph.run()
            physics = graph.nodes["physics"]
            peg2world = physics.engine.part2world("peg")
            joints = {name: joint.type for name, joint in physics.engine.joints.items()}
        finally:
            graph.close()
    return record, peg2world, joints


def test_the_peg_ends_seated_in_the_hole_of_the_imported_block(session):
    _, peg2world, joints = session
    assert np.linalg.norm(peg2world[:3, 3] - SEATED_PEG_POSITION_M) < POSITION_TOLERANCE_M, peg2world[:3, 3]
    tilt_rad = np.arccos(np.clip(peg2world[:3, 2] @ np.array([0.0, 0.0, 1.0]), -1.0, 1.0))
    assert tilt_rad < AXIS_TOLERANCE_RAD
    assert joints == {"block__peg": "revolute"}


def test_the_suggested_insert_then_seat_are_captured_and_the_joints_form_in_order(session):
    record, _, _ = session
    events = read_session(record).events
    joint_events = [(e.kind, e.joint_type) for e in events if e.kind in ("joint_formed", "joint_changed")]
    assert joint_events[:2] == [("joint_formed", "cylindrical"), ("joint_changed", "revolute")]
    assert [e.constraints for e in events if e.kind == "captured"][:2] == [[INSERT], [SEAT]]
    grasp = next(e for e in events if e.kind == "grasped")
    assert grasp.time_s < next(e for e in events if e.kind == "captured").time_s
