"""The glove driver in-process: synthetic grasp and release, relay in degrees, bad input rejected."""

import math

import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from virdas_msgs.msg import GraspState
from virdas_ros.core.errors import InputError
from virdas_ros.nodes.glove_driver import GloveDriver
from virdas_ros.ros.topics import GLOVE_GRASP, GLOVE_JOINT_STATES, STREAM_QOS


def make_driver(ros_graph, **parameters):
    overrides = [Parameter(name, value=value) for name, value in parameters.items()]
    return ros_graph.add_node(GloveDriver(context=ros_graph.context, parameter_overrides=overrides))


def listen(ros_graph):
    joints, grasps = [], []
    listener = ros_graph.create_node("listener")
    listener.create_subscription(JointState, GLOVE_JOINT_STATES, joints.append, STREAM_QOS)
    listener.create_subscription(GraspState, GLOVE_GRASP, grasps.append, STREAM_QOS)
    return joints, grasps, listener


def test_synthetic_glove_grasps_then_releases(ros_graph) -> None:
    joints, grasps, _ = listen(ros_graph)
    make_driver(ros_graph, source="synthetic", rate_hz=200.0, grasp_time_s=0.2, release_time_s=0.6, duration_s=0.8)
    assert ros_graph.spin_until(lambda: any(g.grasping for g in grasps) and not grasps[-1].grasping, 15.0)
    states = [g.grasping for g in grasps]
    assert states[0] is False
    assert sum(a != b for a, b in zip(states, states[1:])) == 2  # one onset, one release
    assert len(joints[0].name) == 10 and len(joints[0].position) == 10
    assert grasps[0].close_threshold_rad == 1.0 and grasps[0].open_threshold_rad == 0.6


def test_relay_converts_degrees_and_rejects_nan(ros_graph) -> None:
    joints, grasps, listener = listen(ros_graph)
    driver = make_driver(ros_graph, source="relay", input_topic="/manus/joint_states", input_unit="deg",
                         close_threshold_rad=1.2, open_threshold_rad=0.5)
    publisher = listener.create_publisher(JointState, "/manus/joint_states", 10)
    assert ros_graph.spin_until(lambda: publisher.get_subscription_count() > 0, 10.0)
    bad = JointState(name=["index", "middle"], position=[math.nan, 10.0])
    mismatched = JointState(name=["index", "middle"], position=[10.0])
    publisher.publish(bad)
    publisher.publish(mismatched)
    assert ros_graph.spin_until(lambda: driver.rejected_count == 2, 10.0)
    closed = JointState(name=["index", "middle"], position=[90.0, 90.0])
    assert ros_graph.spin_until(lambda: (publisher.publish(closed), len(grasps) > 0)[1], 10.0)
    assert joints[0].position.tolist() == pytest.approx([math.pi / 2, math.pi / 2])
    assert grasps[0].grasping is True
    assert grasps[0].flexion_rad == pytest.approx(math.pi / 2)


def test_thresholds_without_hysteresis_are_refused(ros_graph) -> None:
    with pytest.raises(InputError, match="must be greater than open_threshold_rad"):
        GloveDriver(context=ros_graph.context, parameter_overrides=[
            Parameter("close_threshold_rad", value=0.5), Parameter("open_threshold_rad", value=0.7)])


def test_file_source_in_degrees(ros_graph, tmp_path) -> None:
    path = tmp_path / "glove.csv"
    path.write_text("t,index,middle\n0.0,0,0\n0.2,90,90\n0.4,90,90\n")
    joints, grasps, _ = listen(ros_graph)
    make_driver(ros_graph, source="file", file=str(path), input_unit="deg", rate_hz=100.0)
    assert ros_graph.spin_until(lambda: any(g.grasping for g in grasps), 10.0)
    assert joints[0].name == ["index", "middle"]
    assert max(max(j.position) for j in joints) <= math.pi / 2 + 1e-9
