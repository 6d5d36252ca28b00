"""The stiffness controller node in-process, against a fake physics, tracker and glove on the peg-in-hole scene."""

import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PoseStamped, Quaternion, Vector3
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from scipy.spatial.transform import Rotation

from virdas_msgs.msg import (
    AssemblyEvent, GraspState, HandSpring, HandWrench, JointSpec, JointSpecArray, PartState, PartStateArray,
)
from virdas_msgs.msg import StiffnessState as StiffnessStateMsg
from virdas_ros.core.errors import InputError, SceneError
from virdas_ros.nodes.stiffness_controller import StiffnessControllerNode, main
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS,
    CLOCK,
    GLOVE_GRASP,
    HAND_POSE,
    HAND_SPRING,
    HAND_WRENCH,
    JOINT_SPECS,
    LATCHED_QOS,
    PART_STATES,
    STIFFNESS_STATE,
    STREAM_QOS,
)

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "peg_in_hole.yaml"
PEG_POSITION = (0.0, 0.0, 0.04)  # the peg's COM is its frame origin
BLOCK_COM = (0.0, 0.0, 0.0075)
IDENTITY = (0.0, 0.0, 0.0, 1.0)
QUARTER_TURN_Z = tuple(Rotation.from_euler("z", 90, degrees=True).as_quat())


def to_time(t_s: float) -> Time:
    nanoseconds = int(round(t_s * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def force_of(wrench: HandWrench) -> np.ndarray:
    return np.array([wrench.wrench.force.x, wrench.wrench.force.y, wrench.wrench.force.z])


ZERO_WRENCH_TOLERANCE = 1e-12  # N, N m: a zero wrench is written as zeros; a stale one is millinewtons or more


def is_zero(wrench: HandWrench) -> bool:
    w = wrench.wrench
    return bool(np.allclose([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z], 0.0,
                            rtol=0.0, atol=ZERO_WRENCH_TOLERANCE))


class Rig:
    """The node under test with a fake tracker, glove and physics on one private graph."""

    def __init__(self, ros_graph, table_path: Path, **parameters) -> None:
        self.graph = ros_graph
        self.table_path = table_path
        overrides = [Parameter("scene", value=str(SCENE)), Parameter("experience_table", value=str(table_path))]
        # These tests check the spring itself: no weight carried, no delay clamp unless asked for.
        parameters = {"gravity_compensation": False, "loop_delay_s": 0.0, "measure_loop_delay": False, **parameters}
        overrides += [Parameter(name, value=value) for name, value in parameters.items()]
        self.node = ros_graph.add_node(StiffnessControllerNode(context=ros_graph.context, parameter_overrides=overrides))
        rig = ros_graph.create_node("fake_rig")
        self.hand_pub = rig.create_publisher(PoseStamped, HAND_POSE, STREAM_QOS)
        self.glove_pub = rig.create_publisher(GraspState, GLOVE_GRASP, STREAM_QOS)
        self.parts_pub = rig.create_publisher(PartStateArray, PART_STATES, STREAM_QOS)
        self.joints_pub = rig.create_publisher(JointSpecArray, JOINT_SPECS, LATCHED_QOS)
        self.clock_pub = rig.create_publisher(Clock, CLOCK, 10)
        self.wrenches: list[HandWrench] = []
        self.states: list[StiffnessStateMsg] = []
        self.events: list[AssemblyEvent] = []
        self.springs: list[HandSpring] = []
        rig.create_subscription(HandSpring, HAND_SPRING, self.springs.append, STREAM_QOS)
        rig.create_subscription(HandWrench, HAND_WRENCH, self.wrenches.append, STREAM_QOS)
        rig.create_subscription(StiffnessStateMsg, STIFFNESS_STATE, self.states.append, STREAM_QOS)
        rig.create_subscription(AssemblyEvent, ASSEMBLY_EVENTS, self.events.append, STREAM_QOS)
        publishers = (self.hand_pub, self.glove_pub, self.parts_pub, self.joints_pub,
                      self.node.wrench_publisher, self.node.spring_publisher, self.node.state_publisher,
                      self.node.event_publisher)
        assert ros_graph.spin_until(lambda: all(p.get_subscription_count() > 0 for p in publishers), 10.0)
        self.t_s = 1.0

    def parts(self, peg_position=PEG_POSITION, peg_quat=IDENTITY, extra=()) -> None:
        message = PartStateArray()
        message.header.frame_id = "world"
        message.parts = [
            PartState(name="block", pose=PoseStamped().pose, com=Point(x=BLOCK_COM[0], y=BLOCK_COM[1], z=BLOCK_COM[2]),
                      fixed=True),
            PartState(name="peg", com=Point(x=peg_position[0], y=peg_position[1], z=peg_position[2])),
            *extra,
        ]
        message.parts[1].pose.position = Point(x=peg_position[0], y=peg_position[1], z=peg_position[2])
        message.parts[1].pose.orientation = Quaternion(x=peg_quat[0], y=peg_quat[1], z=peg_quat[2], w=peg_quat[3])
        self.parts_pub.publish(message)
        assert self.graph.spin_until(lambda: "peg" in self.node.part_states and np.allclose(
            self.node.part_states["peg"].quat_xyzw, peg_quat) and np.allclose(
            self.node.part_states["peg"].com_m, peg_position), 5.0)

    def hand(self, position, quat=IDENTITY, dt_s: float = 0.001, frame_id: str = "world") -> HandWrench:
        """Send one hand pose; return the one wrench it gives (same stamp)."""
        self.t_s += dt_s
        message = PoseStamped()
        message.header.stamp, message.header.frame_id = to_time(self.t_s), frame_id
        message.pose.position = Point(x=float(position[0]), y=float(position[1]), z=float(position[2]))
        message.pose.orientation = Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3]))
        count = len(self.wrenches)
        self.hand_pub.publish(message)
        springs = len(self.springs)
        assert self.graph.spin_until(lambda: len(self.wrenches) > count, 5.0)
        assert len(self.wrenches) == count + 1, "exactly one wrench per hand pose"
        wrench = self.wrenches[-1]
        assert wrench.header.stamp == message.header.stamp
        if self.node.spring_in_physics and (wrench.part == "" or not is_zero(wrench)):
            # the spring is published before the wrench: one per hand pose (none for a rejected sample)
            assert len(self.springs) == springs + 1, "exactly one spring per hand pose"
            assert self.springs[-1].header.stamp == message.header.stamp
        return wrench

    def glove(self, grasping: bool) -> None:
        message = GraspState(grasping=grasping)
        message.header.stamp = to_time(self.t_s)
        self.glove_pub.publish(message)
        assert self.graph.spin_until(lambda: self.node.glove_grasping == grasping, 5.0)

    def set_clock(self, time_s: float) -> None:
        """Publish /clock and spin until the node's (simulated) clock reads it."""
        assert self.graph.spin_until(lambda: self.clock_pub.get_subscription_count() > 0, 5.0)
        self.clock_pub.publish(Clock(clock=to_time(time_s)))
        assert self.graph.spin_until(lambda: self.node.get_clock().now().nanoseconds == round(time_s * 1e9), 5.0)

    def events_of(self, kind: int) -> list[AssemblyEvent]:
        return [event for event in self.events if event.kind == kind]

    def grasp_peg(self, hand_position=(0.0, 0.0, 0.045)) -> None:
        self.parts()
        assert self.hand(hand_position).part == ""
        self.glove(True)
        assert self.graph.spin_until(lambda: self.events_of(AssemblyEvent.KIND_GRASPED), 5.0)
        assert self.node.held == "peg"


@pytest.fixture
def rig(ros_graph, tmp_path):
    return Rig(ros_graph, tmp_path / "table" / "experience.json")


def test_grasp_picks_the_nearest_movable_part_and_the_force_is_expressed_in_the_scene_frame(rig) -> None:
    rig.parts(peg_quat=QUARTER_TURN_Z)
    rig.hand((0.0, 0.0, 0.02))  # nearer the fixed block's COM (12.5 mm) than the peg's (20 mm)
    rig.glove(True)
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_GRASPED), 5.0)
    grasped = rig.events_of(AssemblyEvent.KIND_GRASPED)[0]
    assert list(grasped.parts) == ["peg"] and grasped.source == "stiffness_controller"
    assert grasped.pose.position.z == pytest.approx(0.04)

    wrench = rig.hand((0.01, 0.0, 0.02))  # 1 cm along world +x
    assert wrench.part == "peg"
    force_world = force_of(wrench)
    # the part frame is turned 90 deg about z (world +x is part -y); the wrench stays in the scene frame
    assert wrench.header.frame_id == "world"
    assert force_world[0] > 0.0 and abs(force_world[1]) < 1e-9 * force_world[0] and abs(force_world[2]) < 1e-12
    assert (wrench.wrench.torque.x, wrench.wrench.torque.y, wrench.wrench.torque.z) == pytest.approx((0, 0, 0), abs=1e-12)

    assert rig.graph.spin_until(lambda: rig.states[-1].header.stamp == wrench.header.stamp, 5.0)
    state = rig.states[-1]
    assert state.grasped and state.part == "peg" and not state.constrained
    assert state.mass_class == -7  # 18 g: class floor(4 log10 0.0184)
    assert state.force_stiffness_n_per_m > 0.0 and state.torque_stiffness_nm_per_rad > 0.0
    assert state.force_damping_n_s_per_m > 0.0 and not state.clamp_active
    assert state.commanded_displacement_m == pytest.approx(0.01)
    assert state.band == StiffnessStateMsg.BAND_BELOW  # commanded 10 mm, the fake part did not move
    assert state.rotation_band == StiffnessStateMsg.BAND_NOT_EVALUATED and math.isnan(state.rotation_ratio)
    assert state.displacement_ratio == pytest.approx(0.0)
    assert state.force_n == pytest.approx(np.linalg.norm(force_world)) and not state.hard_to_assemble
    assert state.header.frame_id == "world"


def test_glove_release_zeros_the_wrench_at_once_and_writes_the_table(rig) -> None:
    assert any("not found" in warning for warning in rig.node.table_warnings)  # the table file does not exist yet
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.0, 0.01, 0.045)))
    assert not rig.table_path.exists()
    count = len(rig.wrenches)
    rig.glove(False)
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_UNGRASPED) and len(rig.wrenches) > count, 5.0)
    assert is_zero(rig.wrenches[-1]) and rig.wrenches[-1].part == ""
    assert "glove opened" in rig.events_of(AssemblyEvent.KIND_UNGRASPED)[0].message
    assert json.loads(rig.table_path.read_text())["format"] == "virdas-experience-table"
    assert rig.graph.spin_until(lambda: not rig.states[-1].grasped, 5.0)
    after = rig.hand((0.0, 0.02, 0.045))
    assert is_zero(after) and after.part == ""


def test_tracker_silence_beyond_the_timeout_zeros_the_wrench(rig) -> None:
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    count = len(rig.wrenches)
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_UNGRASPED), 5.0)  # tracker stopped
    assert len(rig.wrenches) == count + 1 and is_zero(rig.wrenches[-1]) and rig.wrenches[-1].part == ""
    assert "tracker has been silent" in rig.events_of(AssemblyEvent.KIND_UNGRASPED)[0].message
    assert rig.table_path.exists()
    assert rig.node.held is None and rig.node.grasp_pending  # the glove is still closed: re-armed
    # the tracker comes back with the glove still closed: grasped again at its first pose
    # (spring unstretched, so no force yet), pulled from the next one on
    back = rig.hand((0.02, 0.0, 0.045))
    assert is_zero(back) and back.part == "peg"
    assert rig.graph.spin_until(lambda: len(rig.events_of(AssemblyEvent.KIND_GRASPED)) == 2, 5.0)
    assert rig.node.held == "peg"
    assert force_of(rig.hand((0.03, 0.0, 0.045)))[0] > 0.0


def test_after_a_tracker_dropout_only_a_closed_glove_grasps_again_and_only_within_reach(rig) -> None:
    rig.grasp_peg()
    rig.hand((0.01, 0.0, 0.045))
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_UNGRASPED), 5.0)  # tracker stopped
    rig.glove(False)  # opened during the dropout: nothing to resume
    assert not rig.node.grasp_pending
    back = rig.hand((0.0, 0.0, 0.045))
    assert is_zero(back) and back.part == "" and rig.node.held is None
    rig.glove(True)  # a new onset grasps as always
    assert rig.graph.spin_until(lambda: len(rig.events_of(AssemblyEvent.KIND_GRASPED)) == 2, 5.0)
    rig.hand((0.0, 0.0, 0.046))
    assert rig.graph.spin_until(lambda: len(rig.events_of(AssemblyEvent.KIND_UNGRASPED)) == 2, 5.0)  # again
    rejected = len(rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT))
    far = rig.hand((0.3, 0.0, 0.3))  # the tracker returns with the hand out of reach: the re-grasp is refused
    assert is_zero(far) and far.part == "" and rig.node.held is None
    assert rig.graph.spin_until(lambda: len(rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)) == rejected + 1, 5.0)
    assert "no part within" in rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)[-1].message
    moved = rig.hand((0.0, 0.0, 0.045))  # into reach with the glove still closed: not a grasp, as after any refusal
    assert is_zero(moved) and moved.part == "" and rig.node.held is None
    assert len(rig.events_of(AssemblyEvent.KIND_GRASPED)) == 2


def test_tracker_timeout_runs_on_the_simulated_clock(ros_graph, tmp_path) -> None:
    rig = Rig(ros_graph, tmp_path / "experience.json", use_sim_time=True)
    rig.set_clock(10.0)
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    ros_graph.spin_for(0.3)  # wall time passes, simulated time does not: still held
    assert rig.node.held == "peg" and not rig.events_of(AssemblyEvent.KIND_UNGRASPED)
    rig.clock_pub.publish(Clock(clock=to_time(10.05)))
    ros_graph.spin_for(0.1)
    assert rig.node.held == "peg"
    rig.clock_pub.publish(Clock(clock=to_time(10.0 + rig.node.tracker_timeout_s + 0.1)))
    assert ros_graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_UNGRASPED), 5.0)
    assert is_zero(rig.wrenches[-1])


@pytest.mark.parametrize("position, quat, frame_id, reason", [
    ((math.nan, 0.0, 0.045), IDENTITY, "world", "non-finite"),
    ((0.01, 0.0, 0.045), (0.0, 0.0, 0.0, 2.0), "world", "quaternion must have norm 1"),
    ((0.01, 0.0, 0.045), IDENTITY, "tracker", "expected 'world'"),
])
def test_bad_hand_pose_gives_no_force_and_the_node_keeps_working(rig, position, quat, frame_id, reason) -> None:
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    bad = rig.hand(position, quat, frame_id=frame_id)
    assert is_zero(bad) and bad.part == "peg"
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT), 5.0)
    assert reason in rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)[0].message
    assert rig.node.held == "peg"
    good = rig.hand((0.02, 0.0, 0.045))
    assert force_of(good)[0] > 0.0 and good.part == "peg"


def test_grasp_with_nothing_in_reach_is_rejected_and_a_later_grasp_works(rig) -> None:
    rig.parts()
    rig.hand((0.3, 0.0, 0.3))
    rig.glove(True)
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT), 5.0)
    message = rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)[0].message
    assert "no part within 0.05 m" in message and "'peg'" in message
    moved = rig.hand((0.0, 0.0, 0.05))  # into reach, glove still closed: not a grasp onset
    assert is_zero(moved) and moved.part == "" and rig.node.held is None
    rig.glove(False)
    rig.glove(True)
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_GRASPED), 5.0)
    assert force_of(rig.hand((0.0, 0.0, 0.06)))[2] > 0.0


def test_grasp_before_any_hand_pose_waits_for_the_tracker(rig) -> None:
    rig.parts()
    rig.glove(True)
    assert rig.node.held is None and rig.node.grasp_pending
    first = rig.hand((0.0, 0.0, 0.045))
    assert first.part == "peg" and is_zero(first)  # grasped at this pose: spring unstretched
    assert force_of(rig.hand((0.0, 0.0, 0.055)))[2] > 0.0


def test_a_grasp_heard_before_any_part_state_waits_for_them(rig) -> None:
    # As for a controller restarted while the glove is closed: the glove and the tracker are heard first.
    first = rig.hand((0.0, 0.0, 0.045))
    rig.glove(True)
    assert rig.node.held is None and rig.node.grasp_pending and is_zero(first)
    assert not rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)  # not refused: nothing was known
    rig.parts()
    grasped = rig.hand((0.0, 0.0, 0.045))
    assert rig.node.held == "peg" and grasped.part == "peg"
    assert force_of(rig.hand((0.0, 0.0, 0.055)))[2] > 0.0


def test_corrupt_table_file_is_logged_replaced_on_release(ros_graph, tmp_path) -> None:
    table_path = tmp_path / "experience.json"
    table_path.write_text("{not json")
    rig = Rig(ros_graph, table_path)
    assert any("corrupt" in warning for warning in rig.node.table_warnings)
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    rig.glove(False)
    assert ros_graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_UNGRASPED), 5.0)
    assert json.loads(table_path.read_text())["format"] == "virdas-experience-table"


def test_unknown_and_malformed_part_states_are_reported_once_and_ignored(rig) -> None:
    ghost = PartState(name="ghost")
    ghost.pose.orientation.w = 1.0
    for _ in range(3):
        rig.parts(extra=(ghost,))
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT), 5.0)
    rig.graph.spin_for(0.05)
    rejected = rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)
    assert len(rejected) == 1 and "unknown part 'ghost'" in rejected[0].message
    assert "ghost" not in rig.node.part_states
    rig.grasp_peg()
    nan_peg = PartStateArray(parts=[PartState(name="peg", com=Point(x=math.nan))])
    nan_peg.parts[0].pose.orientation.w = 1.0
    rig.parts_pub.publish(nan_peg)
    assert rig.graph.spin_until(lambda: len(rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)) == 2, 5.0)
    assert "non-finite com" in rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)[1].message
    assert np.all(np.isfinite(force_of(rig.hand((0.01, 0.0, 0.045)))))


def test_a_joint_puts_the_part_in_constrained_space_and_flags_wrong_direction_and_hard_assembly(rig) -> None:
    spec = JointSpec(name="block__peg", type="prismatic", parent="block", child="peg",
                     axis_point=Point(x=0.0, y=0.0, z=0.02), axis_direction=Vector3(x=0.0, y=0.0, z=1.0))
    rig.joints_pub.publish(JointSpecArray(joints=[spec]))
    assert rig.graph.spin_until(lambda: len(rig.node.joints) == 1, 5.0)
    rig.grasp_peg()
    assert rig.graph.spin_until(lambda: rig.states and rig.states[-1].constrained, 5.0)
    wrench = rig.hand((0.4, 0.0, 0.045))  # 0.4 m sideways: across the prismatic axis, and far beyond 10 N
    assert force_of(wrench)[0] > 0.0
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_WRONG_DIRECTION)
                                and rig.events_of(AssemblyEvent.KIND_HARD_TO_ASSEMBLE), 5.0)
    hard = rig.events_of(AssemblyEvent.KIND_HARD_TO_ASSEMBLE)[0]
    assert list(hard.parts) == ["peg"] and hard.value > 10.0 and hard.pose.position.z == pytest.approx(0.04)
    assert "maximum assembly force 10 N" in hard.message
    assert rig.graph.spin_until(lambda: rig.states[-1].band == StiffnessStateMsg.BAND_WRONG_DIRECTION, 5.0)
    assert rig.states[-1].hard_to_assemble and rig.states[-1].constrained


def test_the_spring_goes_out_before_the_part_states_are_read_and_again_only_if_the_update_changes_it(
        rig, monkeypatch) -> None:
    """Each pose's spring is sent from the hand pose and the grasp alone (``spring_for``), before the part states
    are read; the update sends its own after it, with the same stamp, only when it differs (the part changed space
    and that space's stiffness differs), and the physics holds the newer."""
    rig.grasp_peg()
    rig.hand((0.001, 0.0, 0.045))  # one spring: Rig.hand checks it
    spring_for = rig.node.controller.spring_for

    def stale(t_s, hand):  # as if the part were about to enter a space of another stiffness
        spring = spring_for(t_s, hand)
        return dataclasses.replace(spring, force_stiffness_n_per_m=spring.force_stiffness_n_per_m + 1.0)
    monkeypatch.setattr(rig.node.controller, "spring_for", stale)
    springs_before, states_before = len(rig.springs), len(rig.states)
    rig.t_s += 0.001
    message = PoseStamped()
    message.header.stamp, message.header.frame_id = to_time(rig.t_s), "world"
    message.pose.position = Point(x=0.002, y=0.0, z=0.045)
    message.pose.orientation.w = 1.0
    rig.hand_pub.publish(message)
    assert rig.graph.spin_until(lambda: len(rig.springs) >= springs_before + 2 and len(rig.states) > states_before, 5.0)
    early, updated = rig.springs[springs_before:springs_before + 2]
    assert early.header.stamp == updated.header.stamp == message.header.stamp
    assert updated.force_stiffness_n_per_m == pytest.approx(rig.states[-1].force_stiffness_n_per_m)
    assert early.force_stiffness_n_per_m == pytest.approx(updated.force_stiffness_n_per_m + 1.0)
    assert [updated.target_position.x, updated.target_position.y, updated.target_position.z] == \
        [early.target_position.x, early.target_position.y, early.target_position.z]


def test_missing_or_unreadable_scene_is_a_one_line_error(ros_graph, tmp_path, capsys) -> None:
    with pytest.raises(InputError, match="parameter scene is required"):
        StiffnessControllerNode(context=ros_graph.context)
    with pytest.raises(SceneError, match="nope.yaml"):
        StiffnessControllerNode(context=ros_graph.context, parameter_overrides=[
            Parameter("scene", value=str(tmp_path / "nope.yaml"))])
    assert main(["stiffness_controller", "--ros-args", "-p", f"scene:={tmp_path / 'nope.yaml'}"]) == 2
    assert "error:" in capsys.readouterr().err


def test_shutdown_saves_the_table(ros_graph, tmp_path) -> None:
    rig = Rig(ros_graph, tmp_path / "experience.json")
    rig.grasp_peg()
    rig.hand((0.01, 0.0, 0.045))
    ros_graph.executor.remove_node(rig.node)
    ros_graph.nodes.remove(rig.node)
    rig.node.destroy_node()
    assert (tmp_path / "experience.json").exists()


def test_non_increasing_stamp_and_unknown_joint_part_are_rejected(rig) -> None:
    rig.joints_pub.publish(JointSpecArray(joints=[JointSpec(name="ghost__peg", type="fixed", parent="ghost", child="peg")]))
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT), 5.0)
    assert "unknown part(s) ['ghost']" in rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)[0].message
    assert rig.node.joints == []
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    stale = rig.hand((0.02, 0.0, 0.045), dt_s=-0.0005)  # older than the previous sample
    assert is_zero(stale) and stale.part == "peg"
    assert rig.graph.spin_until(lambda: len(rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)) == 2, 5.0)
    assert "previous time" in rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)[1].message
    assert force_of(rig.hand((0.02, 0.0, 0.045), dt_s=0.002))[0] > 0.0


def test_a_hand_pose_waiting_behind_a_busy_executor_is_not_a_tracker_dropout(ros_graph, tmp_path) -> None:
    # On one busy executor (the composed graph on a loaded machine) the node's clock can pass the
    # tracker timeout while hand poses wait to be taken, and its timer comes before them in the next
    # wake-up. Simulated time makes that exact here: the clock jumps 0.5 s (timeout 0.25 s), then
    # poses arrive before the node runs again.
    rig = Rig(ros_graph, tmp_path / "experience.json", use_sim_time=True)
    rig.set_clock(10.0)
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    rig.set_clock(10.5)
    before, count = rig.node.hand_poses_received, len(rig.wrenches)
    for step in range(3):  # published without spinning: they wait in the node's queue
        rig.t_s += 0.01
        message = PoseStamped()
        message.header.stamp, message.header.frame_id = to_time(rig.t_s), "world"
        message.pose.position = Point(x=0.011 + 0.001 * step, y=0.0, z=0.045)
        message.pose.orientation = Quaternion(w=1.0)
        rig.hand_pub.publish(message)
    # All three are taken; the controller acts on the newest only (one wrench): the older two had a
    # newer pose waiting behind them.
    assert ros_graph.spin_until(lambda: rig.node.hand_poses_received == before + 3 and len(rig.wrenches) == count + 1, 5.0)
    assert rig.node.hand_poses_superseded == 2
    assert rig.node.held == "peg"
    assert rig.wrenches[-1].part == "peg" and force_of(rig.wrenches[-1])[0] > 0.0
    assert rig.wrenches[-1].header.stamp == to_time(rig.t_s)  # the newest pose's
    assert ros_graph.spin_until(lambda: rig.states and rig.states[-1].header.stamp == rig.wrenches[-1].header.stamp, 5.0)
    assert not rig.events_of(AssemblyEvent.KIND_UNGRASPED) and len(rig.events_of(AssemblyEvent.KIND_GRASPED)) == 1
    # with no pose waiting, the same silence is a dropout as before
    rig.clock_pub.publish(Clock(clock=to_time(11.0)))
    assert ros_graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_UNGRASPED), 5.0)
    assert "tracker has been silent" in rig.events_of(AssemblyEvent.KIND_UNGRASPED)[0].message


def test_a_silent_physics_holds_the_stiffness_instead_of_clamping_it_for_the_outage(ros_graph, tmp_path) -> None:
    """A killed physics is an outage, not a loop delay: the spring must not be softened for it.

    Fed the outage's age, the delay clamp took a held peg's spring from 10 N/m to 7e-4 N/m while
    a killed physics restarted (2.5 s), and the resumed physics dropped the peg. The outage here
    is real (wall) time: the node ages part states by its monotonic clock.
    """
    rig = Rig(ros_graph, tmp_path / "experience.json", loop_delay_s=0.02, measure_loop_delay=True,
              spring_in_physics=False)  # the delay clamp of the plain-wrench loop
    rig.grasp_peg()
    hand_held_still = (0.0, 0.0, 0.046)  # 1 mm from the grasp: below the band's commanded minimum, no tuning
    for _ in range(20):
        rig.parts()
        rig.hand(hand_held_still)
    before = rig.states[-1].force_stiffness_n_per_m
    assert before > 0.0
    outage_ends_s = time.monotonic() + 4.0 * rig.node.part_state_timeout_s
    while time.monotonic() < outage_ends_s:  # the tracker goes on, the physics is silent
        rig.hand(hand_held_still)
    assert rig.node.physics_silent
    during = [state.force_stiffness_n_per_m for state in rig.states[-5:]]
    assert min(during) >= 0.9 * before, (before, during)
    rig.parts()  # the physics is back
    assert rig.graph.spin_until(lambda: not rig.node.physics_silent, 5.0)
    assert force_of(rig.hand(hand_held_still))[2] > 0.0
    assert rig.states[-1].force_stiffness_n_per_m >= 0.9 * before, (before, rig.states[-1].force_stiffness_n_per_m)


def test_a_loop_too_slow_for_a_useful_spring_is_reported_and_its_end_too(ros_graph, tmp_path) -> None:
    """Part states every ~0.15 s (a physics starved of CPU): the clamp softens the spring, and the
    node says so once; when states come at their rate again (the estimate keeps the last second's
    largest delay), it says that the loop is back. The part-state timeout is well above those gaps (1 s):
    a slow spin of this process (a loaded machine) must not turn a slow physics into a silent one."""
    rig = Rig(ros_graph, tmp_path / "experience.json", loop_delay_s=0.02, measure_loop_delay=True,
              spring_in_physics=False, part_state_timeout_s=1.0)  # the delay clamp of the plain-wrench loop
    rig.grasp_peg()
    hand_held_still = (0.0, 0.0, 0.046)
    for _ in range(10):
        rig.parts()
        rig.hand(hand_held_still)
    assert not rig.node.loop_too_slow
    stiff = rig.states[-1].force_stiffness_n_per_m
    for _ in range(4):  # states 0.15 s apart (below part_state_timeout_s: slow, not silent)
        rig.parts()
        pause_ends_s = time.monotonic() + 0.15
        while time.monotonic() < pause_ends_s:
            rig.hand(hand_held_still)
    assert rig.node.loop_too_slow and not rig.node.physics_silent
    assert rig.states[-1].force_stiffness_n_per_m < 0.5 * stiff, (stiff, rig.states[-1].force_stiffness_n_per_m)

    def back_to_rate() -> bool:
        rig.parts()
        rig.hand(hand_held_still)
        return not rig.node.loop_too_slow
    assert rig.graph.spin_until(back_to_rate, 10.0)
    assert rig.node.held == "peg"


def test_a_far_future_stamp_is_rejected_and_does_not_poison_the_poses_after_it(rig) -> None:
    """Accepted, one far-future stamp made every later pose "not after the previous time": the
    held part got zero wrenches until the glove opened, and the tracker timeout never fired."""
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    leap = rig.hand((0.01, 0.0, 0.045), dt_s=1.0e6)
    assert is_zero(leap) and leap.part == "peg"
    assert rig.graph.spin_until(lambda: any("leaps" in e.message for e in rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)), 5.0)
    rig.t_s -= 1.0e6  # the tracker goes on with its own clock
    assert force_of(rig.hand((0.02, 0.0, 0.045)))[0] > 0.0
    assert rig.node.held == "peg" and not rig.events_of(AssemblyEvent.KIND_UNGRASPED)


def test_a_tracker_with_a_new_time_base_is_released_then_grasped_again(rig) -> None:
    """Stamps that go back for good (a tracker restarted on another clock, a looped recording):
    no valid pose, so the tracker timeout releases the part; after it any stamp is a new time
    base and, the glove still closed, the part is grasped again."""
    rig.grasp_peg()
    assert not is_zero(rig.hand((0.01, 0.0, 0.045)))
    rig.t_s -= 0.5
    deadline_s = time.monotonic() + 10.0
    while not rig.events_of(AssemblyEvent.KIND_UNGRASPED) and time.monotonic() < deadline_s:
        assert is_zero(rig.hand((0.01, 0.0, 0.045)))  # every pose of the old base's past is rejected
    # released by the timer (no valid pose for tracker_timeout_s) or by the first pose after it
    # (a new time base), whichever runs first
    assert any(reason in rig.events_of(AssemblyEvent.KIND_UNGRASPED)[0].message for reason in ("silent", "new time base"))
    while len(rig.events_of(AssemblyEvent.KIND_GRASPED)) < 2 and time.monotonic() < deadline_s:
        rig.hand((0.01, 0.0, 0.045))
    assert rig.node.held == "peg"
    assert force_of(rig.hand((0.02, 0.0, 0.045)))[0] > 0.0


def test_stamps_going_back_while_nothing_is_held_are_a_looped_recording_not_an_error(rig) -> None:
    rig.parts()
    rig.hand((0.0, 0.0, 0.045))
    rig.t_s -= 10.0  # the recording starts again
    assert rig.hand((0.0, 0.0, 0.045)).part == ""
    rig.glove(True)
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_GRASPED), 5.0)
    assert not rig.events_of(AssemblyEvent.KIND_REJECTED_INPUT)
    assert force_of(rig.hand((0.01, 0.0, 0.045)))[0] > 0.0


def test_every_hand_pose_gives_the_spring_the_physics_evaluates(rig) -> None:
    """The spring: the part's COM target x0 + P0 in the scene frame, the clamped gains, the hand's
    velocity, the part state it was computed against; empty when nothing is held."""
    rig.parts(peg_quat=QUARTER_TURN_Z)
    rig.hand((0.0, 0.0, 0.045))
    assert rig.springs[-1].part == ""
    rig.glove(True)
    assert rig.graph.spin_until(lambda: rig.events_of(AssemblyEvent.KIND_GRASPED), 5.0)
    assert rig.springs[-1].part == "peg"  # the grasp: unstretched at the part's pose
    grasp_spring = rig.springs[-1]
    assert [grasp_spring.target_position.x, grasp_spring.target_position.y, grasp_spring.target_position.z] == \
        pytest.approx(PEG_POSITION)
    wrench = rig.hand((0.01, 0.0, 0.045), dt_s=0.01)  # 1 cm along +x in 10 ms
    spring, state = rig.springs[-1], rig.states[-1]
    assert spring.part == "peg" and spring.header.frame_id == "world" and not spring.geometric
    target = np.array([spring.target_position.x, spring.target_position.y, spring.target_position.z])
    np.testing.assert_allclose(target, np.array(PEG_POSITION) + [0.01, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose([spring.target_orientation.x, spring.target_orientation.y, spring.target_orientation.z,
                                spring.target_orientation.w], QUARTER_TURN_Z, atol=1e-9)
    assert spring.force_stiffness_n_per_m == pytest.approx(state.force_stiffness_n_per_m)
    assert spring.force_damping_n_s_per_m == pytest.approx(state.force_damping_n_s_per_m)
    assert spring.hand_linear_velocity.x == pytest.approx(1.0)  # 1 cm in 10 ms
    assert [spring.part_com.x, spring.part_com.y, spring.part_com.z] == pytest.approx(PEG_POSITION)
    # the wrench is what that spring gives on that part state (at the COM, in the scene frame)
    expected_world = spring.force_stiffness_n_per_m * 0.01 + spring.force_damping_n_s_per_m * 1.0
    np.testing.assert_allclose(force_of(wrench), [expected_world, 0.0, 0.0], atol=1e-9)
    rig.glove(False)
    assert rig.graph.spin_until(lambda: rig.springs[-1].part == "", 5.0)
