"""The physics node's conversions: joint specs to joints (with their rejections), hand inputs, part states, markers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from scipy.spatial.transform import Rotation

from virdas_msgs.msg import HandSpring, HandWrench, JointSpec, PartStateArray
from virdas_ros.core.errors import InputError, PhysicsError
from virdas_ros.core.joint_motion import JointDef
from virdas_ros.core.joint_ranges import declared_joints
from virdas_ros.physics.interface import PartOutputs
from virdas_ros.ros.conversions import pose_matrix
from virdas_ros.ros.physics_messages import (
    joint_def_from_msg, joints_from_specs, spring_from_msg, states_cdr, wrench_from_msg,
)


def pose(position_m, yaw_rad: float = 0.0) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_euler("z", yaw_rad).as_matrix()
    matrix[:3, 3] = position_m
    return matrix


class SpecEngine:
    """The engine's side of joint specs: part poses, the joints it holds, its check of a joint."""

    part_names = ("rail", "slider", "door")

    def __init__(self) -> None:
        self.poses = {"rail": pose([0.1, 0.0, 0.0], math.pi / 2), "slider": pose([0.1, 0.0, 0.01]), "door": np.eye(4)}
        self.joints: dict[str, JointDef] = {}

    def part2world(self, part: str) -> np.ndarray:
        return self.poses[part]

    def validate_joint(self, joint: JointDef) -> None:
        if joint.child == "door":
            raise PhysicsError(f"joint {joint.name!r}: the door cannot be joined here")


def spec(name="rail__slider", type="prismatic", parent="rail", child="slider", axis=(1.0, 0.0, 0.0), stroke_m=(0.0, 0.0)):
    message = JointSpec(name=name, type=type, parent=parent, child=child)
    message.axis_point.x = 0.01
    message.axis_direction.x, message.axis_direction.y, message.axis_direction.z = axis
    message.translation_lower_m, message.translation_upper_m = stroke_m
    return message


def test_a_spec_s_geometry_goes_from_its_parent_s_frame_to_the_scene_at_the_parent_s_pose_now():
    rail2world = pose([0.1, 0.0, 0.0], math.pi / 2)
    joint = joint_def_from_msg(spec(stroke_m=(-0.02, 0.03)), rail2world)
    np.testing.assert_allclose(joint.axis_point_m, [0.1, 0.01, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(joint.axis_direction, [0.0, 1.0, 0.0], rtol=0, atol=1e-12)
    assert joint.translation_range_m == pytest.approx((-0.02, 0.03))
    np.testing.assert_array_equal(joint.child2parent, np.eye(4))  # the message's default pose: the identity
    assert joint_def_from_msg(spec(type="free")) is None
    with pytest.raises(PhysicsError, match="needs axis_direction"):
        joint_def_from_msg(spec(axis=(0.0, 0.0, 0.0)))


def test_a_pose_without_a_unit_quaternion_is_none_and_a_set_one_its_matrix():
    message = JointSpec()
    message.child2parent.orientation.w = 0.0
    assert pose_matrix(message.child2parent) is None  # all zero: unset
    message.child2parent.orientation.w = 1.0
    message.child2parent.position.z = 0.02
    np.testing.assert_allclose(pose_matrix(message.child2parent), pose([0.0, 0.0, 0.02]), rtol=0, atol=0)
    message.child2parent.position.x = math.nan
    assert pose_matrix(message.child2parent) is None


def test_the_specs_become_joints_and_each_bad_one_a_rejection_in_order():
    engine = SpecEngine()
    specs = [spec(), spec("rail__x", type="other"), spec("ghost__slider", parent="ghost"), spec("any", type="free"),
             spec("rail__door", child="door")]
    joints, rejections = joints_from_specs(specs, engine, {})
    assert [joint.name for joint in joints] == ["rail__slider"]
    assert rejections == [
        ("joint 'rail__x': type 'other' has no realization; the parts stay unjoined", ["rail", "slider"]),
        ("joint 'ghost__slider': unknown parent part 'ghost'", ["ghost", "slider"]),
        ("joint 'rail__door': the door cannot be joined here", ["rail", "door"]),
    ]


def test_a_spec_whose_range_contradicts_the_scene_keeps_the_joint_the_engine_holds():
    engine = SpecEngine()
    engine.poses.update(rail=np.eye(4), slider=np.eye(4))  # the spec's zero (its child2parent) is the scene's
    declared = JointDef.make("rail__slider", "prismatic", "rail", "slider", axis_point_m=[0.01, 0.0, 0.0],
                             axis_direction=[1, 0, 0], translation_range_m=(-0.05, 0.05))
    scene = declared_joints([declared], engine.poses)
    wider, = joints_from_specs([spec()], engine, scene)[0]  # unlimited: bounded by the scene's stroke
    assert wider.translation_range_m == pytest.approx((-0.05, 0.05), abs=1e-12)
    engine.joints["rail__slider"] = wider
    joints, rejections = joints_from_specs([spec(stroke_m=(0.06, 0.08))], engine, scene)
    assert joints == [wider]
    (text, parts), = rejections
    assert text.endswith("does not overlap the scene's [-50, 50] mm; the joint is kept as it was")
    assert parts == ["rail", "slider"]
    engine.joints.clear()
    assert joints_from_specs([spec(stroke_m=(0.06, 0.08))], engine, scene)[1][0][0].endswith("the joint is not formed")


def test_hand_inputs_name_a_known_part_and_are_checked():
    message = HandWrench(part="slider")
    message.wrench.force.x = 2.0
    force_n, torque_nm = wrench_from_msg(message, ("slider",))
    np.testing.assert_array_equal(force_n, [2.0, 0.0, 0.0])
    np.testing.assert_array_equal(torque_nm, [0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="hand wrench names unknown part 'slider'"):
        wrench_from_msg(message, ("peg",))
    message.header.frame_id = "peg"
    with pytest.raises(InputError, match="hand wrench on 'slider' is in frame 'peg', expected 'world'"):
        wrench_from_msg(message, ("slider",))
    message.header.frame_id = "world"
    message.wrench.force.y = math.inf
    with pytest.raises(InputError, match="non-finite"):
        wrench_from_msg(message, ("slider",))
    spring = HandSpring(part="peg", force_stiffness_n_per_m=50.0)
    spring.header.stamp = Time(sec=3, nanosec=500_000_000)
    spring.target_orientation.w = 1.0
    held = spring_from_msg(spring, ("peg",))
    assert held.part_name == "peg" and held.stamp_s == pytest.approx(3.5) and held.force_stiffness_n_per_m == 50.0
    with pytest.raises(InputError, match="hand spring names unknown part 'peg'"):
        spring_from_msg(spring, ("slider",))


def test_part_states_carry_every_part_with_the_held_ones_grasped():
    outputs = PartOutputs(("peg", "block"), np.array([[0.0, 0.0, 0.1], [0.2, 0.0, 0.0]]),
                          np.array([[0.0, 0.0, 0.0, 1.0]] * 2), np.array([[0.0, 0.0, 0.12], [0.2, 0.0, 0.02]]),
                          np.array([[0.0, 0.0, -0.5], [0.0, 0.0, 0.0]]), np.zeros((2, 3)), (False, True), (False, False))
    states = deserialize_message(states_cdr(Time(sec=1), outputs, {"peg"}), PartStateArray)
    peg, block = states.parts
    assert (peg.name, peg.grasped, peg.fixed) == ("peg", True, False)
    assert (block.name, block.grasped, block.fixed) == ("block", False, True)
    assert peg.com.z == pytest.approx(0.12) and peg.pose.position.z == pytest.approx(0.1)
    assert peg.twist.linear.z == pytest.approx(-0.5) and states.header.stamp.sec == 1
