"""The tracker driver in-process: synthetic, file and relay sources, unit/axis conversion, NaN rejection."""

import math

import pytest
from geometry_msgs.msg import PoseStamped, TransformStamped
from rclpy.parameter import Parameter

from virdas_ros.core.errors import InputError
from virdas_ros.nodes.tracker_driver import TrackerDriver
from virdas_ros.ros.topics import HAND_POSE, STREAM_QOS


def make_driver(ros_graph, **parameters):
    overrides = [Parameter(name, value=value) for name, value in parameters.items()]
    return ros_graph.add_node(TrackerDriver(context=ros_graph.context, parameter_overrides=overrides))


def collect(ros_graph, topic=HAND_POSE, message_type=PoseStamped):
    received = []
    listener = ros_graph.create_node("listener")
    listener.create_subscription(message_type, topic, received.append, STREAM_QOS)
    return received, listener


def test_synthetic_approach_insert_starts_above_the_hole(ros_graph) -> None:
    received, _ = collect(ros_graph)
    make_driver(ros_graph, source="synthetic", rate_hz=200.0, frame_id="world")
    assert ros_graph.spin_until(lambda: len(received) >= 5, 10.0)
    first = received[0]
    assert first.header.frame_id == "world"
    assert first.pose.position.z == pytest.approx(0.10)
    assert first.pose.orientation.w == pytest.approx(1.0)


def test_file_source_publishes_the_trajectory_with_device_stamps(ros_graph, tmp_path) -> None:
    path = tmp_path / "hand.tum"
    path.write_text("100.0 0 0 100 0 0 0 1\n100.5 0 0 50 0 0 0 1\n")  # millimetres
    received, _ = collect(ros_graph)
    make_driver(ros_graph, source="file", file=str(path), position_unit="mm", stamp_source="device", rate_hz=100.0)
    assert ros_graph.spin_until(lambda: len(received) >= 3, 10.0)
    first = received[0]
    assert first.header.stamp.sec == 100
    assert first.pose.position.z == pytest.approx(0.10, abs=0.003)
    stamps_s = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in received]
    assert all(b > a for a, b in zip(stamps_s, stamps_s[1:]))


def test_malformed_file_fails_at_construction_naming_file_and_line(ros_graph, tmp_path) -> None:
    path = tmp_path / "broken.tum"
    path.write_text("0 0 0 0 0 0 0 1\n0.1 0 0 0 oops 0 0 1\n")
    with pytest.raises(InputError, match=r"broken\.tum:2: 'oops' is not a number"):
        TrackerDriver(context=ros_graph.context, parameter_overrides=[
            Parameter("source", value="file"), Parameter("file", value=str(path))])


def test_bad_parameter_is_a_clear_error(ros_graph) -> None:
    with pytest.raises(InputError, match="parameter source must be one of relay, file, synthetic"):
        TrackerDriver(context=ros_graph.context, parameter_overrides=[Parameter("source", value="vicon")])


def test_relay_of_y_up_millimetre_transforms_becomes_z_up_metres(ros_graph) -> None:
    received, listener = collect(ros_graph)
    driver = make_driver(ros_graph, source="relay", input_topic="/vicon/hand/hand", input_type="TransformStamped",
                         position_unit="mm", axis_convention="y_up", stamp_source="device")
    publisher = listener.create_publisher(TransformStamped, "/vicon/hand/hand", 10)
    assert ros_graph.spin_until(lambda: publisher.get_subscription_count() > 0, 10.0)
    message = TransformStamped()
    message.header.stamp.sec = 42
    message.transform.translation.y = 250.0  # 250 mm up, y-up
    message.transform.rotation.w = 1.0
    assert ros_graph.spin_until(lambda: (publisher.publish(message), len(received) > 0)[1], 10.0)
    pose = received[0].pose
    assert (pose.position.x, pose.position.y, pose.position.z) == pytest.approx((0.0, 0.0, 0.25))
    assert received[0].header.stamp.sec == 42
    assert driver.rejected_count == 0


def test_relay_rejects_nan_poses_and_keeps_running(ros_graph) -> None:
    received, listener = collect(ros_graph)
    driver = make_driver(ros_graph, source="relay", input_topic="/mocap/pose")
    publisher = listener.create_publisher(PoseStamped, "/mocap/pose", 10)
    assert ros_graph.spin_until(lambda: publisher.get_subscription_count() > 0, 10.0)
    bad = PoseStamped()
    bad.pose.position.x = math.nan
    bad.pose.orientation.w = 1.0
    zero_quaternion = PoseStamped()
    zero_quaternion.pose.orientation.w = 0.0  # the default is the identity, w = 1
    good = PoseStamped()
    good.pose.position.x = 0.5
    good.pose.orientation.w = 1.0
    publisher.publish(bad)
    publisher.publish(zero_quaternion)
    assert ros_graph.spin_until(lambda: driver.rejected_count >= 2, 10.0)
    assert received == []
    assert ros_graph.spin_until(lambda: (publisher.publish(good), len(received) > 0)[1], 10.0)
    assert all(m.pose.position.x == pytest.approx(0.5, abs=1e-12) for m in received)  # through the axis transform
    assert driver.rejected_count == 2


def test_integer_numbers_are_accepted_and_wrong_types_are_clear_errors(ros_graph) -> None:
    driver = make_driver(ros_graph, rate_hz=100, start_m=[0, 0, 1])
    assert driver.rate_hz == 100.0 and driver.motion.start_m == (0.0, 0.0, 1.0)
    with pytest.raises(InputError, match="parameter rate_hz must be a number, got 'fast'"):
        TrackerDriver(context=ros_graph.context, parameter_overrides=[Parameter("rate_hz", value="fast")])
    with pytest.raises(InputError, match="tracker_driver: Trying to set parameter 'source'"):
        TrackerDriver(context=ros_graph.context, parameter_overrides=[Parameter("source", value=3)])


def test_the_timer_keeps_the_rate_publishing_the_samples_a_late_tick_missed(ros_graph) -> None:
    """Samples lie on the grid start + k / rate_hz: a late tick publishes the ones it missed (the
    rclpy timer alone gave 752 of 1,000 per second in the soak). Stamps are the samples' times."""
    received, _ = collect(ros_graph)
    driver = make_driver(ros_graph, source="synthetic", rate_hz=1000.0)
    assert ros_graph.spin_until(lambda: len(received) >= 300, 20.0)
    stamps_ns = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in received]
    steps = [(b - a) / 1e6 for a, b in zip(stamps_ns, stamps_ns[1:])]  # [ms]
    assert all(abs(step - round(step)) < 1e-3 and round(step) >= 1 for step in steps), steps
    # every grid step is there except the ones skipped after a stall (none on a quiet machine)
    assert sum(round(step) - 1 for step in steps) <= driver.skipped_count
    assert driver.published_count == driver.last_sample_index + 1 - driver.skipped_count
