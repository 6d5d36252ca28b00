"""ros2msg schemas from installed .msg files and QoS YAML, checked against rosbags and mcap-ros2 parsers."""

import pytest
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_types_from_msg

from virdas_ros.bag.qos import dump_offered_qos, parse_offered_qos, playback_qos
from virdas_ros.bag.schemas import MSG_DELIMITER, message_definition, msg_dependencies, type_hash
from virdas_ros.core.errors import BagError
from virdas_ros.ros.topics import LATCHED_QOS, STREAM_QOS


def test_pose_stamped_definition_lists_each_dependency_once_as_rosbag2_does() -> None:
    text = message_definition("geometry_msgs/msg/PoseStamped")
    sections = text.split(MSG_DELIMITER)
    names = [section.splitlines()[0] for section in sections[1:]]
    assert names == ["MSG: geometry_msgs/Pose", "MSG: geometry_msgs/Point", "MSG: geometry_msgs/Quaternion",
                     "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert "std_msgs/Header header" in sections[0]


def test_custom_message_definition_parses_with_rosbags() -> None:
    text = message_definition("virdas_msgs/msg/JointSpecArray")
    assert "MSG: virdas_msgs/JointSpec" in text
    types = get_types_from_msg(text, "virdas_msgs/msg/JointSpecArray")
    assert "virdas_msgs/msg/JointSpecArray" in types


def test_dependencies_skip_primitives_comments_and_constants() -> None:
    text = "# Header is a comment\nuint8 KIND=1\nstring<=10 label\nPoint[] points\nstd_msgs/Header header\n"
    assert msg_dependencies(text, "geometry_msgs") == {"geometry_msgs/Point", "std_msgs/Header"}


def test_unknown_type_is_a_clear_error() -> None:
    with pytest.raises(BagError, match="no .msg definition of 'acme_msgs/msg/Widget' installed"):
        message_definition("acme_msgs/msg/Widget")
    assert type_hash("acme_msgs/msg/Widget") == ""


def test_type_hash_matches_rosbags_rihs01() -> None:
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    assert type_hash("geometry_msgs/msg/PoseStamped") == store.hash_rihs01("geometry_msgs/msg/PoseStamped")


def test_qos_yaml_is_what_rosbags_parses_as_rosbag2_v9() -> None:
    text = dump_offered_qos([STREAM_QOS, LATCHED_QOS])
    assert text.startswith("- history: keep_last\n  depth: 1000\n  reliability: reliable\n")
    parsed = parse_qos(text)
    assert [q.depth for q in parsed] == [1000, 1]
    assert parsed[1].durability.name == "TRANSIENT_LOCAL"
    assert parse_offered_qos(text)[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}


def test_playback_qos_is_latched_only_if_all_publishers_were() -> None:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    assert playback_qos(dump_offered_qos([LATCHED_QOS])).durability == DurabilityPolicy.TRANSIENT_LOCAL
    mixed = playback_qos(dump_offered_qos([LATCHED_QOS, STREAM_QOS]))
    assert mixed.durability == DurabilityPolicy.VOLATILE and mixed.reliability == ReliabilityPolicy.RELIABLE
    with pytest.raises(BagError, match="not valid YAML"):
        parse_offered_qos("- [unclosed")
