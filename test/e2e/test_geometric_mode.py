"""The demo's geometric session: the peg follows the hand, no dynamics, stops on the hole's bottom and seats (25.0 mm)."""

from pathlib import Path

import numpy as np
import pytest

from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.physics.engine import BulletEngine
from virdas_ros.physics.scene_loader import load_scene
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"


SEATED_Z_M = 0.025  # the peg's centre with its end on the hole's bottom (10 mm) and 15 mm half length


def deepest_penetration_m(peg_positions_m: np.ndarray, peg_quaternions_xyzw: np.ndarray) -> float:
    """The deepest the recorded peg poses go into the block or the ground, by Bullet's closest points on the scene."""
    engine = BulletEngine(load_scene(SCENE), mode="geometric")
    try:
        com_part_m = engine.bodies[engine.index_of("peg")].com_part_m
        from scipy.spatial.transform import Rotation

        rotations = Rotation.from_quat(peg_quaternions_xyzw)
        coms_m = peg_positions_m + rotations.apply(com_part_m)
        return max(max(engine.penetration("peg", com_m, quaternion).values(), default=0.0)
                   for com_m, quaternion in zip(coms_m, peg_quaternions_xyzw))
    finally:
        engine.close()


def run_geometric_session(ros_graph, tmp_path, extra_parameters=None):
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, mode="geometric", record=tmp_path / "session.mcap",
                                       experience_table=tmp_path / "experience.json",
                                       extra_parameters=extra_parameters or {}), ros_graph.context)
    try:
        graph.run()
    finally:
        graph.close()
    return read_session(tmp_path / "session.mcap")


def test_in_geometric_mode_the_peg_follows_the_hand_into_the_hole_and_seats_without_entering_the_block(ros_graph, tmp_path):
    """`virdas demo`'s geometric session (the same graph options), on simulated time: its outcome does
    not depend on the machine's speed."""
    session = run_geometric_session(ros_graph, tmp_path)
    events = session.events
    grasp_s = next(e.time_s for e in events if e.kind == "grasped")
    capture = next(e for e in events if e.kind == "captured")
    assert capture.constraints == ["peg_insert"]
    # Carried in free space (grasp to capture) the peg was lifted with the hand (to 55 mm, 40 mm
    # up) and brought over the hole; lag under load is allowed for, an offset is not.
    peg = session.part_positions_m["peg"]
    carried = (session.part_time_s > grasp_s) & (session.part_time_s < capture.time_s)
    assert carried.sum() > 100
    assert abs(peg[carried][:, 2].max() - session.hand_positions_m[:, 2].max()) < 2e-3
    # No dynamics: the peg never fell, and it ends on the hole's axis.
    assert peg[:, 2].min() > 0.0149
    assert np.hypot(*peg[-1, :2]) < 1e-4
    # The hand pushes the peg 10 mm past the hole's bottom (its recorded pose goes down to the peg's
    # start height). The insert's cylindrical joint forms first, then the seat is captured and the
    # peg ends seated, never inside the block (or the ground) by more than 0.5 mm.
    assert session.hand_positions_m[:, 2].min() < SEATED_Z_M - 5e-3
    assert next(e.joint_type for e in events if e.kind == "joint_formed") == "cylindrical"
    assert session.joint_timeline[-1][1] == [("block__peg", "revolute")]
    assert peg[-1, 2] == pytest.approx(SEATED_Z_M, abs=0.2e-3)
    assert deepest_penetration_m(peg, session.part_quaternions_xyzw["peg"]) <= 0.5e-3
    assert all(e.parts == ["peg", "block"] for e in events if e.kind == "interference")


def test_a_seat_captured_only_at_contact_is_reached_because_the_bottom_stops_the_peg(ros_graph, tmp_path):
    """The same session with the capture distance at 0.12 mm: the seat is not captured on the way down
    (it is at 1 mm), so the hand pushes the peg into the hole's bottom. The bottom stops it, one
    interference event names the peg, the block and the depth asked for, the seat is captured at
    contact and the peg ends seated."""
    session = run_geometric_session(ros_graph, tmp_path, {"constraint_manager": {"capture_distance_m": 0.00012}})
    events = session.events
    interference = [e for e in events if e.kind == "interference"]
    assert interference and all(e.parts == ["peg", "block"] for e in interference)
    assert len(interference) == 1  # once per contact episode, not once per step
    # the hand's pose at that moment is below the seat by more than the tolerance the stop allows
    assert interference[0].value > 0.1e-3 and "into 'block'" in interference[0].message
    seat = next(e for e in events if e.kind == "captured" and e.constraints == ["peg_seat"])
    assert seat.time_s >= interference[0].time_s - 0.011  # captured at contact (states come every 10 ms)
    assert session.joint_timeline[-1][1] == [("block__peg", "revolute")]
    peg = session.part_positions_m["peg"]
    assert peg[-1, 2] == pytest.approx(SEATED_Z_M, abs=0.2e-3)
    assert deepest_penetration_m(peg, session.part_quaternions_xyzw["peg"]) <= 0.5e-3
