"""A real rosbag2 recording, written by rosbags (an independent producer), with a type not installed here."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from virdas_ros.bag.info import bag_info
from virdas_ros.nodes.bag_player import BagPlayer
from virdas_ros.ros.topics import STREAM_QOS

WIDGET_MSG = "std_msgs/Header header\nstring label\nfloat64[] readings_n\n"
START_NS = 1_700_000_000_000_000_000


@pytest.fixture
def rosbag2_dir(tmp_path) -> Path:
    """A rosbag2 bag directory (metadata.yaml + MCAP) with poses and an uninstalled acme_msgs/msg/Widget."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(WIDGET_MSG, "acme_msgs/msg/Widget"))
    Pose, Header, Time = (store.types[n] for n in ("geometry_msgs/msg/PoseStamped", "std_msgs/msg/Header",
                                                   "builtin_interfaces/msg/Time"))
    Pose_, Point, Quaternion = (store.types[n] for n in ("geometry_msgs/msg/Pose", "geometry_msgs/msg/Point",
                                                         "geometry_msgs/msg/Quaternion"))
    Widget = store.types["acme_msgs/msg/Widget"]
    infinite = QosTime(sec=9223372036, nsec=854775807)
    qos = Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, infinite, infinite,
              QosLiveliness.AUTOMATIC, infinite, False)
    path = tmp_path / "rosbag2_session"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        pose_connection = writer.add_connection("/hand/pose", "geometry_msgs/msg/PoseStamped", typestore=store,
                                                offered_qos_profiles=[qos])
        widget_connection = writer.add_connection("/acme/widget", "acme_msgs/msg/Widget", typestore=store,
                                                  offered_qos_profiles=[qos])
        for i in range(40):
            time_ns = START_NS + i * 20_000_000
            header = Header(Time(time_ns // 10**9, time_ns % 10**9), "world")
            pose = Pose(header, Pose_(Point(0.0, 0.0, 0.1 - 0.001 * i), Quaternion(0.0, 0.0, 0.0, 1.0)))
            writer.write(pose_connection, time_ns, store.serialize_cdr(pose, pose.__msgtype__))
            widget = Widget(header, f"w{i}", np.array([1.0 * i]))
            writer.write(widget_connection, time_ns + 1, store.serialize_cdr(widget, widget.__msgtype__))
    return path


def test_info_reads_a_rosbag2_directory(rosbag2_dir) -> None:
    text, scan = bag_info(rosbag2_dir)
    assert scan.complete and scan.problems == []
    assert scan.topics["/acme/widget"].type_name == "acme_msgs/msg/Widget"
    assert scan.topics["/hand/pose"].message_count == 40
    assert "Rate: 50.00 Hz" in text and "written by rosbags" in text


def test_player_skips_the_uninstalled_type_clearly_and_plays_the_rest(ros_graph, rosbag2_dir) -> None:
    received = []
    ros_graph.create_node("listener").create_subscription(PoseStamped, "/hand/pose", received.append, STREAM_QOS)
    player = ros_graph.add_node(BagPlayer(context=ros_graph.context, parameter_overrides=[
        Parameter("bag", value=str(rosbag2_dir)), Parameter("start_paused", value=True), Parameter("rate", value=4.0)]))
    assert player.skipped_topics == {"/acme/widget": "message type 'acme_msgs/msg/Widget' is not installed"}
    assert ros_graph.spin_until(lambda: player._topic_publishers["/hand/pose"].get_subscription_count() > 0)
    player.playback_clock.resume()
    assert ros_graph.spin_until(lambda: len(received) == 40, 10.0)
    assert received[-1].pose.position.z == pytest.approx(0.1 - 0.039)
    assert received[0].header.frame_id == "world"


def test_cli_play_names_the_skipped_topic_without_a_traceback(ros_graph, rosbag2_dir) -> None:
    mcap_file = next(rosbag2_dir.glob("*.mcap"))
    process = subprocess.run([sys.executable, "-m", "virdas_ros.cli.main", "bag", "play", str(mcap_file),
                              "--rate", "20"], env=ros_graph.env(), capture_output=True, text=True, timeout=60)
    assert process.returncode == 0, process.stderr
    assert "skipped /acme/widget: message type 'acme_msgs/msg/Widget' is not installed" in process.stderr
    assert "published 40 messages" in process.stderr
    assert "Traceback" not in process.stderr
