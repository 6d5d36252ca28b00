"""End to end: the peg-in-hole recording replayed through the whole composed graph.

The session must end assembled (the peg seated in the hole within a stated tolerance), form
the insert's cylindrical joint and then the seat's revolute joint in that order, and leave an
MCAP recording that an independent reader (rosbags, CRCs checked) reads whole.
"""

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"
# Designed assembly: the peg's frame (its centre) on the hole's axis, its lower end on the
# hole's bottom (z = 10 mm), so its centre at z = 25 mm.
SEATED_PEG_POSITION_M = np.array([0.0, 0.0, 0.025])
POSITION_TOLERANCE_M = 1.0e-3   # the capture distance: a seat is captured within 1 mm
AXIS_TOLERANCE_RAD = np.radians(1.0)


def run_composed(ros_graph, tmp_path, **options):
    record = tmp_path / "session.mcap"
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, record=record,
                                       experience_table=tmp_path / "experience.json", **options), ros_graph.context)
    try:
        graph.run()
        physics = graph.nodes["physics"]
        peg2world = physics.engine.part2world("peg")
        joints = {name: joint.type for name, joint in physics.engine.joints.items()}
    finally:
        graph.close()
    return record, peg2world, joints


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    from virdas_ros.testing.ros_harness import ros_graph

    tmp_path = tmp_path_factory.mktemp("e2e")
    with ros_graph() as graph:
        return run_composed(graph, tmp_path)


def test_the_peg_ends_seated_in_the_hole(session):
    _, peg2world, joints = session
    assert np.linalg.norm(peg2world[:3, 3] - SEATED_PEG_POSITION_M) < POSITION_TOLERANCE_M, peg2world[:3, 3]
    tilt_rad = np.arccos(np.clip(peg2world[:3, 2] @ np.array([0.0, 0.0, 1.0]), -1.0, 1.0))
    assert tilt_rad < AXIS_TOLERANCE_RAD
    assert joints == {"block__peg": "revolute"}


def test_the_insert_then_the_seat_are_captured_and_the_joints_form_in_order(session):
    record, _, _ = session
    events = read_session(record).events
    joint_events = [(e.kind, e.joint_type) for e in events if e.kind in ("joint_formed", "joint_changed")]
    assert joint_events[:2] == [("joint_formed", "cylindrical"), ("joint_changed", "revolute")]
    captured = [e.constraints for e in events if e.kind == "captured"]
    assert captured[:2] == [["peg_insert"], ["peg_seat"]]
    grasp = next(e for e in events if e.kind == "grasped")
    first_capture = next(e for e in events if e.kind == "captured")
    assert grasp.time_s < first_capture.time_s  # carried there by the hand, not by falling


def rosbags_decode(store, raw: bytes, typename: str) -> int:
    """Decode a CDR message with rosbags' deserializer; the number of payload bytes it used."""
    assert bytes(raw[:2]) == b"\x00\x01"  # little-endian CDR
    msgdef = store.get_msgdef(typename)
    _, used = msgdef.deserialize_cdr_le(memoryview(raw)[4:], 0, msgdef.cls, store)
    return used


def test_the_session_recording_is_complete_and_read_by_rosbags(session):
    record, _, _ = session
    store = get_typestore(Stores.ROS2_JAZZY)
    counts: dict[str, int] = {}
    with RosbagsReader(record) as reader:
        for connection in reader.connections:
            if connection.msgtype not in store.types:
                store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        for connection, _, raw in reader.messages():
            decoded_bytes = rosbags_decode(store, raw, connection.msgtype)
            # rosbags' own size check rejects Fast CDR's alignment after an empty float64[]
            # (JointState's velocity and effort); all that may be left over is such padding.
            assert len(raw) - 4 - decoded_bytes <= 8, connection.topic  # up to 4 per empty float64[]
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    for topic in ("/hand/pose", "/glove/grasp", "/hand/wrench", "/parts/states", "/assembly/joint_specs",
                  "/assembly/events", "/assembly/stiffness", "/visualization/markers"):
        assert counts.get(topic, 0) > 0, f"{topic} missing from the recording"
    # Nothing the player sent was lost on the way into the recording: 8.5 s at 100 Hz.
    assert counts["/hand/pose"] == 851
    assert counts["/hand/wrench"] >= 851


def test_the_session_report_has_its_timeline_plots_and_renders(session, tmp_path):
    from virdas_ros.report.writer import write_report

    record, _, _ = session
    report = write_report(read_session(record), tmp_path / "report", SCENE)
    text = report.read_text()
    assert "| joint_formed | block, peg | peg_insert | cylindrical |" in text
    assert "## Assembly force and stiffness" in text and "| peg |" in text
    for picture in ("force_stiffness.png", "trajectories.png", "render_00.png"):
        assert (report.parent / picture).stat().st_size > 10_000


def test_after_the_glove_opens_there_is_no_stale_force(session):
    record, _, _ = session
    data = read_session(record)
    release = next(e for e in data.events if e.kind == "ungrasped")
    assert "glove opened" in release.message
    after = data.wrench_time_s > release.time_s + 0.01
    assert after.sum() > 50
    np.testing.assert_allclose(data.wrench_force_norm_n[after], 0.0, rtol=0, atol=1e-12)  # N


def test_a_second_replay_on_simulated_time_gives_bitwise_identical_part_states(session, ros_graph, tmp_path):
    from virdas_ros.cli.replay import part_state_series

    first_record, _, _ = session
    second_record, _, _ = run_composed(ros_graph, tmp_path)
    first, second = part_state_series(first_record), part_state_series(second_record)
    assert len(first) > 900 and sorted(first) == sorted(second)  # 9.5 s of states at 100 Hz
    assert all(first[stamp] == second[stamp] for stamp in first)


def test_on_the_sessions_clock_the_held_peg_follows_the_hands_displacement(session):
    from virdas_ros.report.follow import follow_metrics, read_follow_series

    record, _, _ = session
    series = read_follow_series(record, "peg")  # rosbags, on the header stamps
    grasp_s = min(t for t, kind in series.events if kind == 8)        # KIND_GRASPED
    capture_s = min(t for t, kind in series.events if kind == 0)      # KIND_CAPTURED: free space ends
    metrics = follow_metrics(series.hand_time_s, series.hand_position_m, series.part_time_s, series.part_com_m,
                             grasp_s, capture_s)
    assert metrics.duration_s > 3.0, metrics
    assert metrics.rms_m < 3.0e-3 and metrics.lag_s <= 0.050, metrics
