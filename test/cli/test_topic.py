"""`virdas topic` against a live graph: the command runs as its own process, like a second shell."""

import subprocess
import sys

import pytest
from geometry_msgs.msg import PoseStamped

from virdas_ros.cli.main import main
from virdas_ros.cli.topic import rate_statistics


def start_command(ros_graph, *arguments):
    return subprocess.Popen(
        [sys.executable, "-m", "virdas_ros.cli.main", "topic", *arguments],
        env=ros_graph.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def run_while_spinning(ros_graph, process, timeout_s=30.0):
    finished = ros_graph.spin_until(lambda: process.poll() is not None, timeout_s)
    if not finished:
        process.kill()
    stdout, stderr = process.communicate()
    assert finished, f"command did not finish; stderr: {stderr}"
    return process.returncode, stdout, stderr


@pytest.fixture
def hand_pose_publisher(ros_graph):
    node = ros_graph.create_node("fake_tracker")
    publisher = node.create_publisher(PoseStamped, "/hand/pose", 10)
    count = [0]

    def publish():
        message = PoseStamped()
        message.header.frame_id = "world"
        message.pose.position.x = 0.25
        message.pose.orientation.w = 1.0
        publisher.publish(message)
        count[0] += 1

    node.create_timer(0.01, publish)
    return count


def test_topic_list_in_another_process_shows_this_graphs_topic(ros_graph, hand_pose_publisher):
    returncode, stdout, _ = run_while_spinning(ros_graph, start_command(ros_graph, "list", "-t", "--spin-time", "4"))
    assert returncode == 0
    assert "/hand/pose [geometry_msgs/msg/PoseStamped]" in stdout.splitlines()


def test_topic_echo_once_prints_a_live_message_as_yaml(ros_graph, hand_pose_publisher):
    returncode, stdout, stderr = run_while_spinning(
        ros_graph, start_command(ros_graph, "echo", "/hand/pose", "--once"))
    assert returncode == 0, stderr
    assert "frame_id: world" in stdout
    assert "    x: 0.25" in stdout
    assert stdout.count("---") == 1


def test_topic_echo_count_prints_that_many_messages(ros_graph, hand_pose_publisher):
    returncode, stdout, stderr = run_while_spinning(
        ros_graph, start_command(ros_graph, "echo", "hand/pose", "--count", "3"))
    assert returncode == 0, stderr
    assert stdout.count("---") == 3


def test_topic_info_counts_publishers(ros_graph, hand_pose_publisher):
    returncode, stdout, _ = run_while_spinning(ros_graph, start_command(ros_graph, "info", "/hand/pose", "--spin-time", "4"))
    assert returncode == 0
    assert "Type: geometry_msgs/msg/PoseStamped" in stdout
    assert "Publisher count: 1" in stdout


def test_topic_hz_reports_the_rate_of_a_100_hz_publisher(ros_graph, hand_pose_publisher):
    returncode, stdout, stderr = run_while_spinning(
        ros_graph, start_command(ros_graph, "hz", "/hand/pose", "--duration", "2.5"))
    assert returncode == 0, stderr
    rates = [float(line.split(":")[1]) for line in stdout.splitlines() if line.startswith("average rate")]
    assert rates, stdout
    # The timer runs at 100 Hz; a loaded CI machine may slip, never double it.
    assert 50.0 < rates[-1] < 120.0
    assert "min:" in stdout and "std dev:" in stdout


def test_topic_echo_without_publisher_says_so_and_exits_1(ros_graph):
    returncode, stdout, stderr = run_while_spinning(
        ros_graph, start_command(ros_graph, "echo", "/nonexistent", "--wait-timeout", "0.5"))
    assert returncode == 1
    assert stdout == ""
    assert "topic '/nonexistent' has no publisher" in stderr
    assert "Traceback" not in stderr


def test_unknown_subcommand_prints_usage_and_fails(capsys):
    assert main(["frobnicate"]) == 2
    err = capsys.readouterr().err
    assert "usage: virdas" in err and "unknown command 'frobnicate'" in err


def test_unknown_topic_verb_prints_usage_and_fails(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["topic", "shout"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'shout'" in capsys.readouterr().err


def test_rate_statistics_of_regular_intervals():
    stats = rate_statistics([0.0, 0.1, 0.2, 0.30000000001])
    assert stats["rate_hz"] == pytest.approx(10.0)
    assert stats["min_s"] == pytest.approx(0.1)
    assert stats["max_s"] == pytest.approx(0.1)
    assert stats["std_dev_s"] == pytest.approx(0.0, abs=1e-9)
    assert rate_statistics([1.0]) is None
