"""Write-then-read round trips: our reader, the mcap library (CRCs on) and rosbags (an independent reader)."""

from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from geometry_msgs.msg import PoseStamped
from virdas_msgs.msg import GraspState
from virdas_ros.bag.reader import BagReader

START_NS = 1_735_689_600_000_000_000  # the sample recording's first log time (conftest.py)


def test_every_message_reads_back_equal_with_our_reader(tmp_path: Path, bag_writer) -> None:
    path = tmp_path / "session.mcap"
    poses, grasps = bag_writer(path)
    reader = BagReader(path)
    messages = list(reader.messages())
    assert reader.complete and reader.problems == []
    got_poses = [deserialize_message(m.data, PoseStamped) for m in messages if m.topic == "/hand/pose"]
    got_grasps = [deserialize_message(m.data, GraspState) for m in messages if m.topic == "/glove/grasp"]
    assert got_poses == poses and got_grasps == grasps
    assert [m.log_time_ns for m in messages][:2] == [START_NS, START_NS + 5_000_000]


def test_mcap_library_reads_profile_schemas_metadata_and_messages(tmp_path: Path, bag_writer) -> None:
    path = tmp_path / "session.mcap"
    poses, grasps = bag_writer(path, compression="none")
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            "geometry_msgs/msg/PoseStamped": "ros2msg", "virdas_msgs/msg/GraspState": "ros2msg"}
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["offered_qos_profiles"].startswith("- history: keep_last")
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        assert summary.statistics.message_count == 400
        (record,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        assert record.metadata["ros_distro"] == "jazzy"
        info = yaml.safe_load(record.metadata["serialized_metadata"])
        assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["message_count"] == 400
        assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == {
            "/hand/pose": 200, "/glove/grasp": 200}
        decoded = list(reader.iter_decoded_messages())
    x = [d.decoded_message.pose.position.x for d in decoded if d.channel.topic == "/hand/pose"]
    assert x == [p.pose.position.x for p in poses]
    flags = [d.decoded_message.grasping for d in decoded if d.channel.topic == "/glove/grasp"]
    assert flags == [g.grasping for g in grasps]


def test_rosbags_reads_it_as_a_rosbag2_file(tmp_path: Path, bag_writer) -> None:
    path = tmp_path / "session.mcap"
    poses, grasps = bag_writer(path)  # lz4 chunks, CRCs checked by rosbags
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(path) as reader:
        assert reader.message_count == 400
        for connection in reader.connections:
            if connection.msgtype not in store.types:
                store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
            assert connection.ext.offered_qos_profiles[0].depth == 1000
        got = {"/hand/pose": [], "/glove/grasp": []}
        for connection, timestamp, raw in reader.messages():
            got[connection.topic].append((timestamp, store.deserialize_cdr(raw, connection.msgtype)))
    assert [m.pose.position.z for _, m in got["/hand/pose"]] == [p.pose.position.z for p in poses]
    assert [m.flexion_rad for _, m in got["/glove/grasp"]] == [g.flexion_rad for g in grasps]
    assert got["/hand/pose"][0][0] == START_NS
    # and what rosbags re-serializes, rclpy reads as the original (bytes may differ: rclpy leaves
    # CDR padding uninitialised)
    again = bytes(store.serialize_cdr(got["/hand/pose"][3][1], "geometry_msgs/msg/PoseStamped"))
    assert deserialize_message(again, PoseStamped) == poses[3]
