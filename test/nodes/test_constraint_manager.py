"""The constraint manager node in-process: capture from part states, latched joint specs, bad input."""

import math

import pytest
from rclpy.parameter import Parameter

from virdas_msgs.msg import AssemblyEvent, HandWrench, JointSpecArray, PartState, PartStateArray
from virdas_ros.nodes.constraint_manager import ConstraintManagerNode
from virdas_ros.ros import topics

SLOT = """
parts:
  r1: {position: [0, 0, 0]}
  r2: {position: [0.5, 0.5, 0.5]}
features:
  a: {part: r1, plane: {point: [0, 0, 0], normal: [0, 0, 1]}}
  a2: {part: r2, plane: {point: [0, 0, 0], normal: [0, 0, -1]}}
  b: {part: r1, plane: {point: [0, 0, 0], normal: [0, 1, 0]}}
  b2: {part: r2, plane: {point: [0, 0, 0], normal: [0, -1, 0]}}
  c: {part: r1, plane: {point: [0, 0, 0], normal: [1, 0, 0]}}
  c2: {part: r2, plane: {point: [0, 0, 0], normal: [1, 0, 0]}}
  zero: {part: r2, axis: {point: [0, 0, 0], direction: [0, 0, 0]}}
constraints:
  mate_a: {type: mate, a: a, b: a2}
  mate_b: {type: mate, a: b, b: b2}
  align_c: {type: align, a: c, b: c2}
  broken: {type: insert, a: c, b: zero}
"""


@pytest.fixture
def slot_scene(tmp_path):
    path = tmp_path / "slot.yaml"
    path.write_text(SLOT)
    return str(path)


def start_manager(ros_graph, scene, **parameters):
    parameters = {"capture_distance_m": 0.005, **parameters}  # the tests place parts a few mm apart
    overrides = [Parameter("scene", value=scene)] + [Parameter(k, value=v) for k, v in parameters.items()]
    return ros_graph.add_node(ConstraintManagerNode(context=ros_graph.context, parameter_overrides=overrides))


class Probe:
    """A test node that publishes part states and wrenches and collects specs and events."""

    def __init__(self, ros_graph, name="probe"):
        self.node = ros_graph.create_node(name)
        self.specs: list[JointSpecArray] = []
        self.events: list[AssemblyEvent] = []
        self.states = self.node.create_publisher(PartStateArray, topics.PART_STATES, topics.STREAM_QOS)
        self.wrench = self.node.create_publisher(HandWrench, topics.HAND_WRENCH, topics.STREAM_QOS)
        self.node.create_subscription(JointSpecArray, topics.JOINT_SPECS, self.specs.append, topics.LATCHED_QOS)
        self.node.create_subscription(AssemblyEvent, topics.ASSEMBLY_EVENTS, self.events.append, topics.EVENT_QOS)
        self.stamp_s = 1.0

    def publish_poses(self, **positions):
        message = PartStateArray()
        self.stamp_s += 0.1
        message.header.stamp.sec = int(self.stamp_s)
        message.header.stamp.nanosec = int((self.stamp_s % 1) * 1e9)
        for name, (x, y, z) in positions.items():
            state = PartState(name=name)
            state.pose.position.x, state.pose.position.y, state.pose.position.z = x, y, z
            state.pose.orientation.w = 1.0
            message.parts.append(state)
        self.states.publish(message)

    def joint_types(self):
        return [joint.type for joint in self.specs[-1].joints] if self.specs else None


def test_joints_form_as_parts_come_together_and_late_subscribers_get_them(ros_graph, slot_scene):
    start_manager(ros_graph, slot_scene)
    probe = Probe(ros_graph)
    assert ros_graph.spin_until(lambda: probe.specs and probe.specs[-1].joints == [], 10)
    assert ros_graph.spin_until(lambda: probe.states.get_subscription_count() > 0, 10)

    # Only the a-a' planes within capture distance: planar.
    probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.3, 0.002))
    assert ros_graph.spin_until(lambda: probe.joint_types() == ["planar"], 10)
    # Then the b-b' planes too: prismatic; then c-c': fixed (the paper's Fig. 1 sequence).
    probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.001, 0.0))
    assert ros_graph.spin_until(lambda: probe.joint_types() == ["prismatic"], 10)
    probe.publish_poses(r1=(0, 0, 0), r2=(0.001, 0.0, 0.0))
    assert ros_graph.spin_until(lambda: probe.joint_types() == ["fixed"], 10)
    spec = probe.specs[-1].joints[0]
    assert (spec.parent, spec.child, spec.dof) == ("r1", "r2", 0)
    assert sorted(spec.constraints) == ["align_c", "mate_a", "mate_b"]

    kinds = [event.kind for event in probe.events]
    assert ros_graph.spin_until(
        lambda: [e.kind for e in probe.events].count(AssemblyEvent.KIND_CAPTURED) == 3, 10)
    kinds = [event.kind for event in probe.events]
    assert AssemblyEvent.KIND_JOINT_FORMED in kinds and AssemblyEvent.KIND_JOINT_CHANGED in kinds
    # The bad relation was rejected at start-up and named.
    rejected = [e for e in probe.events if e.kind == AssemblyEvent.KIND_REJECTED_INPUT]
    assert any("'zero'" in e.message for e in rejected)

    late = Probe(ros_graph, "late_subscriber")
    assert ros_graph.spin_until(lambda: late.joint_types() == ["fixed"], 10)


def test_prismatic_axis_lies_along_the_intersection_of_the_mated_planes(ros_graph, slot_scene):
    start_manager(ros_graph, slot_scene)
    probe = Probe(ros_graph)
    assert ros_graph.spin_until(lambda: probe.states.get_subscription_count() > 0, 10)
    probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.0, 0.0))
    assert ros_graph.spin_until(lambda: probe.joint_types() == ["prismatic"], 10)
    direction = probe.specs[-1].joints[0].axis_direction
    assert abs(direction.x) == pytest.approx(1.0, abs=1e-9)
    assert math.isinf(probe.specs[-1].joints[0].translation_upper_m)


def test_a_restarted_manager_recovers_its_joints_from_the_part_states(ros_graph, slot_scene):
    first = start_manager(ros_graph, slot_scene)
    probe = Probe(ros_graph)
    assert ros_graph.spin_until(lambda: probe.states.get_subscription_count() > 0, 10)
    probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.0, 0.0))
    assert ros_graph.spin_until(lambda: probe.joint_types() == ["prismatic"], 10)

    ros_graph.nodes.remove(first)
    ros_graph.executor.remove_node(first)
    first.destroy_node()
    probe.specs.clear()
    start_manager(ros_graph, slot_scene)
    # The new manager starts from the scene's poses (no joint) and re-captures from live states.
    assert ros_graph.spin_until(lambda: probe.states.get_subscription_count() > 0, 10)

    def republished():
        probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.0, 0.0))
        return probe.joint_types() == ["prismatic"]

    assert ros_graph.spin_until(republished, 10)


def test_nan_pose_is_rejected_and_the_node_keeps_serving(ros_graph, slot_scene):
    start_manager(ros_graph, slot_scene)
    probe = Probe(ros_graph)
    assert ros_graph.spin_until(lambda: probe.states.get_subscription_count() > 0, 10)
    probe.publish_poses(r1=(0, 0, 0), r2=(math.nan, 0.0, 0.0))
    assert ros_graph.spin_until(
        lambda: any(e.kind == AssemblyEvent.KIND_REJECTED_INPUT and "non-finite" in e.message for e in probe.events), 10)
    probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.0, 0.0))
    assert ros_graph.spin_until(lambda: probe.joint_types() == ["prismatic"], 10)


def test_a_pull_above_the_release_force_releases_the_relation(ros_graph, slot_scene):
    start_manager(ros_graph, slot_scene, release_force_n=2.0)
    probe = Probe(ros_graph)
    assert ros_graph.spin_until(lambda: probe.states.get_subscription_count() > 0, 10)
    probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.3, 0.0))
    assert ros_graph.spin_until(lambda: probe.joint_types() == ["planar"], 10)
    assert ros_graph.spin_until(lambda: probe.wrench.get_subscription_count() > 0, 10)
    pull = HandWrench(part="r2")
    pull.wrench.force.z = 10.0  # away from r1's a plane: a separating force
    probe.wrench.publish(pull)
    ros_graph.spin_for(0.2)

    def released():
        probe.publish_poses(r1=(0, 0, 0), r2=(0.3, 0.3, 0.0))
        return any(e.kind == AssemblyEvent.KIND_RELEASED for e in probe.events)

    assert ros_graph.spin_until(released, 10)
    assert ros_graph.spin_until(lambda: probe.joint_types() == [], 10)


def test_missing_scene_parameter_is_a_clear_error(ros_graph):
    from virdas_ros.core.errors import VirdasError

    with pytest.raises(VirdasError, match="parameter 'scene'"):
        ConstraintManagerNode(context=ros_graph.context)


def test_the_console_script_reports_a_missing_scene_in_one_line(ros_graph, tmp_path):
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "virdas_ros.nodes.constraint_manager", "--ros-args",
         "-p", f"scene:={tmp_path / 'absent.yaml'}"],
        env=ros_graph.env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "absent.yaml: no such file" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_scene_with_parts_that_have_no_features_is_served(ros_graph):
    """hinge_slider.yaml has a base plate with no features; the relations of the others form joints."""
    from pathlib import Path

    scene = str(Path(__file__).resolve().parents[2] / "scenes" / "hinge_slider.yaml")
    start_manager(ros_graph, scene, capture_distance_m=0.001)
    probe = Probe(ros_graph)
    assert ros_graph.spin_until(lambda: probe.specs and sorted(
        (j.name, j.type) for j in probe.specs[-1].joints) == [("post__door", "revolute"), ("rail__slider", "prismatic")], 10)
