"""CDR without rclpy objects: header stamps read from the bytes; part states, hand springs and hand wrenches packed by
one struct each (the bytes rclpy would write, read back by rclpy and by rosbags), part states decoded."""

import math
from pathlib import Path

import struct

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from virdas_msgs.msg import HandSpring, HandWrench, PartState, PartStateArray
from virdas_msgs.msg import StiffnessState as StiffnessStateMsg
from virdas_ros.physics.interface import PartOutputs
from virdas_ros.core.errors import InputError
from virdas_ros.core.stiffness import SpringCommand
from virdas_ros.core.stiffness.records import SpringState, StiffnessState
from virdas_ros.ros.cdr import (
    HandSpringEncoder, HandWrenchEncoder, PartStatesEncoder, StiffnessStateEncoder, decode_hand_spring, decode_part_states,
    decode_pose_stamped, header_stamp,
)

MSG_DIR = Path(__file__).resolve().parents[2] / "msg_defs" / "virdas_msgs" / "msg"


def outputs_of(names: tuple[str, ...], seed: int = 0) -> PartOutputs:
    rng = np.random.default_rng(seed)
    n = len(names)
    quaternions = rng.normal(size=(n, 4))
    return PartOutputs(names, rng.normal(size=(n, 3)), quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True),
                       rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                       tuple(bool(i % 2) for i in range(n)), tuple(bool(i % 3 == 0) for i in range(n)))


def rclpy_message(sec: int, nanosec: int, frame_id: str, outputs: PartOutputs, held) -> PartStateArray:
    """The same array built field by field as rclpy message objects."""
    message = PartStateArray()
    message.header.stamp, message.header.frame_id = Time(sec=sec, nanosec=nanosec), frame_id
    for i, name in enumerate(outputs.names):
        state = PartState(name=name, fixed=outputs.fixed[i], constrained=outputs.constrained[i], grasped=name in held)
        p, q, c = outputs.part_positions_m[i], outputs.quaternions_xyzw[i], outputs.com_positions_m[i]
        v, w = outputs.linear_m_s[i], outputs.angular_rad_s[i]
        state.pose.position.x, state.pose.position.y, state.pose.position.z = (float(x) for x in p)
        o = state.pose.orientation
        o.x, o.y, o.z, o.w = (float(x) for x in q)
        state.twist.linear.x, state.twist.linear.y, state.twist.linear.z = (float(x) for x in v)
        state.twist.angular.x, state.twist.angular.y, state.twist.angular.z = (float(x) for x in w)
        state.com.x, state.com.y, state.com.z = (float(x) for x in c)
        message.parts.append(state)
    return message


# Names of every length modulo 8, so that each alignment of the doubles after a name occurs.
NAME_SETS = [(), ("peg",), ("peg", "block"), ("a", "bb", "ccc", "dddd", "eeeee", "ffffff", "ggggggg", "hhhhhhhh"),
             ("base", "crank", "rod", "slider", "pin_1", "pin_2", "link_a", "link_b", "cover", "shaft", "gear")]


@pytest.mark.parametrize("names", NAME_SETS, ids=lambda names: f"{len(names)}_parts")
@pytest.mark.parametrize("frame_id", ["scene", "world", ""])
def test_the_bytes_are_rclpys_and_read_back_as_the_same_message(names, frame_id) -> None:
    outputs, held = outputs_of(names), set(names[:1])
    encoder = PartStatesEncoder(names, frame_id)
    data = encoder.encode(12, 345_678, outputs, held)
    reference = rclpy_message(12, 345_678, frame_id, outputs, held)
    expected = serialize_message(reference)
    assert len(data) == len(expected) == encoder.size
    # Fast CDR leaves alignment padding as it found it, so compare where the packed bytes are not padding.
    padding = np.frombuffer(encoder.padding_mask(), dtype=bool)
    assert np.array_equal(np.frombuffer(data, np.uint8)[~padding], np.frombuffer(expected, np.uint8)[~padding])
    assert deserialize_message(data, PartStateArray) == reference


def test_rosbags_reads_the_bytes_as_the_interface_defines_them() -> None:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ("PartState", "PartStateArray"):
        types.update(get_types_from_msg((MSG_DIR / f"{name}.msg").read_text(), f"virdas_msgs/msg/{name}"))
    typestore.register(types)
    outputs = outputs_of(("peg", "block"), seed=3)
    decoded = typestore.deserialize_cdr(PartStatesEncoder(outputs.names, "scene").encode(7, 9, outputs, {"block"}),
                                        "virdas_msgs/msg/PartStateArray")
    assert (decoded.header.stamp.sec, decoded.header.stamp.nanosec, decoded.header.frame_id) == (7, 9, "scene")
    peg, block = decoded.parts
    assert (peg.name, peg.grasped, block.name, block.grasped) == ("peg", False, "block", True)
    assert [block.pose.orientation.x, block.pose.orientation.y, block.pose.orientation.z, block.pose.orientation.w] == \
        outputs.quaternions_xyzw[1].tolist()
    assert [peg.twist.angular.x, peg.twist.angular.y, peg.twist.angular.z] == outputs.angular_rad_s[0].tolist()
    assert [peg.com.x, peg.com.y, peg.com.z] == outputs.com_positions_m[0].tolist()


def test_outputs_of_other_parts_are_refused() -> None:
    with pytest.raises(ValueError, match="encoder of"):
        PartStatesEncoder(("peg",), "scene").encode(0, 0, outputs_of(("block",)), set())


@pytest.mark.parametrize("names", NAME_SETS, ids=lambda names: f"{len(names)}_parts")
def test_rclpys_bytes_decode_to_the_same_values(names) -> None:
    outputs, held = outputs_of(names, seed=5), set(names[-1:])
    decoded = decode_part_states(serialize_message(rclpy_message(3, 4, "scene", outputs, held)))
    assert (decoded.sec, decoded.nanosec, decoded.frame_id, decoded.names) == (3, 4, "scene", list(names))
    expected = np.hstack((outputs.part_positions_m, outputs.quaternions_xyzw, outputs.linear_m_s, outputs.angular_rad_s,
                          outputs.com_positions_m)).reshape(len(names), 16)
    assert np.array_equal(decoded.values, expected)
    assert decoded.fixed == list(outputs.fixed) and decoded.constrained == list(outputs.constrained)
    assert decoded.grasped == [name in held for name in names]


def test_bytes_that_are_not_part_states_are_a_clear_error() -> None:
    data = PartStatesEncoder(("peg", "block"), "scene").encode(1, 2, outputs_of(("peg", "block")), set())
    for broken in (data[:-5], data[:30], b"\x00\x00\x00\x00" + data[4:], b"", data[:12] + b"\xff\xff\xff\x7f" + data[16:]):
        with pytest.raises(InputError, match="part states"):
            decode_part_states(broken)


@pytest.mark.parametrize("sec, nanosec", [(0, 0), (12, 345), (-3, 999_999_999), (2**31 - 1, 2**32 - 1)])
def test_the_header_stamp_is_read_from_the_serialized_message(sec, nanosec) -> None:
    message = PartStateArray(parts=[PartState(name="peg"), PartState(name="block")])
    message.header.stamp.sec, message.header.stamp.nanosec, message.header.frame_id = sec, nanosec, "scene"
    assert header_stamp(serialize_message(message)) == (sec, nanosec)


def test_a_big_endian_stamp_is_read_and_anything_else_is_refused() -> None:
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 7, 8) + b"\x00" * 8
    assert header_stamp(big_endian) == (7, 8)
    with pytest.raises(InputError, match="not a CDR message"):
        header_stamp(b"\x00\x07\x00\x00" + b"\x00" * 12)


def same_bytes_but_padding(data: bytes, expected: bytes, padding_mask: bytes) -> bool:
    """Equal where the packed bytes are not alignment padding (Fast CDR leaves padding as it found it)."""
    padding = np.frombuffer(padding_mask, dtype=bool)
    return len(data) == len(expected) == len(padding) and np.array_equal(
        np.frombuffer(data, np.uint8)[~padding], np.frombuffer(expected, np.uint8)[~padding])


def unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q)


def spring_values(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    return dict(target_position_m=rng.normal(size=3), target_quat_xyzw=unit(rng.normal(size=4)),
                force_stiffness_n_per_m=float(rng.uniform(1, 900)), torque_stiffness_nm_per_rad=float(rng.uniform(0, 2)),
                force_damping_n_s_per_m=float(rng.uniform(0, 9)), torque_damping_nm_s_per_rad=float(rng.uniform(0, 1)),
                hand_velocity_m_s=rng.normal(size=3), hand_angular_velocity_rad_s=rng.normal(size=3),
                carried_force_n=rng.normal(size=3), geometric=bool(seed % 2), part_state_stamp=(seed, 1000 * seed + 7),
                part_com_m=rng.normal(size=3), part_quat_xyzw=unit(rng.normal(size=4)))


def encoded_spring(encoder: HandSpringEncoder, sec: int, nanosec: int, part: str, values: dict) -> bytes:
    """The spring of ``values`` packed by ``encoder``."""
    spring = SpringCommand(values["target_position_m"], values["target_quat_xyzw"], values["force_stiffness_n_per_m"],
                           values["force_damping_n_s_per_m"], values["torque_stiffness_nm_per_rad"],
                           values["torque_damping_nm_s_per_rad"], values["hand_velocity_m_s"],
                           values["hand_angular_velocity_rad_s"])
    return encoder.encode(sec, nanosec, part, spring, values["carried_force_n"], values["geometric"],
                          values["part_state_stamp"], values["part_com_m"], values["part_quat_xyzw"])


def rclpy_spring(sec: int, nanosec: int, frame_id: str, part: str, values: dict) -> HandSpring:
    """The same spring built field by field as an rclpy message object."""
    spring = HandSpring(part=part, geometric=values["geometric"])
    spring.header.stamp, spring.header.frame_id = Time(sec=sec, nanosec=nanosec), frame_id
    for target, vector in ((spring.target_position, values["target_position_m"]), (spring.part_com, values["part_com_m"]),
                           (spring.hand_linear_velocity, values["hand_velocity_m_s"]),
                           (spring.hand_angular_velocity, values["hand_angular_velocity_rad_s"]),
                           (spring.carried_force, values["carried_force_n"])):
        target.x, target.y, target.z = (float(v) for v in vector)
    for target, quaternion in ((spring.target_orientation, values["target_quat_xyzw"]),
                               (spring.part_orientation, values["part_quat_xyzw"])):
        target.x, target.y, target.z, target.w = (float(v) for v in quaternion)
    for field in ("force_stiffness_n_per_m", "torque_stiffness_nm_per_rad", "force_damping_n_s_per_m",
                  "torque_damping_nm_s_per_rad"):
        setattr(spring, field, values[field])
    spring.part_state_stamp = Time(sec=values["part_state_stamp"][0], nanosec=values["part_state_stamp"][1])
    return spring


# Part names of every length modulo 8 (and none: the empty spring), so that each alignment after a name occurs.
PART_NAMES = ["", "a", "bb", "peg", "dddd", "slider", "ggggggg", "hhhhhhhh", "pin_2_long_name"]


@pytest.mark.parametrize("part", PART_NAMES)
@pytest.mark.parametrize("frame_id", ["scene", "world"])
def test_a_spring_is_the_bytes_rclpy_writes_and_reads_back_as_the_same_message(part, frame_id) -> None:
    encoder = HandSpringEncoder(frame_id)
    for seed in range(3):  # the struct cached per part is used again
        values = spring_values(seed)
        data = encoded_spring(encoder, 5 + seed, 123_456 + seed, part, values)
        reference = rclpy_spring(5 + seed, 123_456 + seed, frame_id, part, values)
        assert same_bytes_but_padding(data, serialize_message(reference), encoder.padding_mask(part))
        assert deserialize_message(data, HandSpring) == reference


@pytest.mark.parametrize("part", PART_NAMES)
def test_a_wrench_is_the_bytes_rclpy_writes_and_reads_back_as_the_same_message(part) -> None:
    force_n, torque_nm = np.array([1.5, -2.0, 9.81]), np.array([0.01, 0.0, -0.3])
    data = HandWrenchEncoder("scene").encode(9, 8, part, force_n, torque_nm)
    reference = HandWrench(part=part)
    reference.header.stamp, reference.header.frame_id = Time(sec=9, nanosec=8), "scene"
    f, t = reference.wrench.force, reference.wrench.torque
    f.x, f.y, f.z = force_n.tolist()
    t.x, t.y, t.z = torque_nm.tolist()
    assert same_bytes_but_padding(data, serialize_message(reference), HandWrenchEncoder("scene").padding_mask(part))
    assert deserialize_message(data, HandWrench) == reference


@pytest.mark.parametrize("part", PART_NAMES)
@pytest.mark.parametrize("frame_id", ["scene", "world", ""])
def test_rclpys_bytes_of_a_spring_decode_to_its_values(part, frame_id) -> None:
    for seed in range(3):
        values = spring_values(seed)
        decoded = decode_hand_spring(serialize_message(rclpy_spring(7, 1000 + seed, frame_id, part, values)))
        assert (decoded.sec, decoded.nanosec, decoded.part, decoded.geometric) == (7, 1000 + seed, part, values["geometric"])
        assert decoded.frame_id == frame_id
        expected = np.concatenate([values["target_position_m"], values["target_quat_xyzw"],
                                   [values[k] for k in ("force_stiffness_n_per_m", "torque_stiffness_nm_per_rad",
                                                        "force_damping_n_s_per_m", "torque_damping_nm_s_per_rad")],
                                   values["hand_velocity_m_s"], values["hand_angular_velocity_rad_s"],
                                   values["carried_force_n"]])
        np.testing.assert_array_equal(decoded.values, expected)


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00", b"\x00\x00\x00\x00" + bytes(64), b"\x00\x01\x00\x00" + bytes(20)])
def test_bytes_that_are_not_a_spring_are_a_clear_error(data) -> None:
    with pytest.raises(InputError, match="hand spring"):
        decode_hand_spring(data)


@pytest.mark.parametrize("frame_id", ["", "w", "world", "map_frame"])  # every padding the frame's length gives
def test_rclpys_bytes_of_a_pose_stamped_decode_to_its_values(frame_id) -> None:
    from geometry_msgs.msg import PoseStamped

    rng = np.random.default_rng(len(frame_id))
    for seed in range(3):
        values = rng.normal(size=7)
        message = PoseStamped()
        message.header.stamp, message.header.frame_id = Time(sec=1_700_000_000 + seed, nanosec=999_999_999), frame_id
        p, o = message.pose.position, message.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = (float(v) for v in values)
        decoded = decode_pose_stamped(serialize_message(message))
        assert (decoded.sec, decoded.nanosec, decoded.frame_id) == (1_700_000_000 + seed, 999_999_999, frame_id)
        assert decoded.stamp_ns == (1_700_000_000 + seed) * 1_000_000_000 + 999_999_999
        np.testing.assert_array_equal(decoded.values, values)


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00", b"\x00\x00\x00\x00" + bytes(64), b"\x00\x01\x00\x00" + bytes(20)])
def test_bytes_that_are_not_a_pose_stamped_are_a_clear_error(data) -> None:
    with pytest.raises(InputError, match="pose"):
        decode_pose_stamped(data)


BANDS = ("not_evaluated", "below", "in", "above", "wrong_direction")


def stiffness_state(part: str, seed: int) -> StiffnessState:
    rng = np.random.default_rng(seed)

    def spring(k: int) -> SpringState:
        ratio = math.nan if (seed + k) % 3 == 0 else float(rng.uniform(0, 2))
        return SpringState(stiffness=float(rng.uniform(1, 900)), stiffness_used=float(rng.uniform(1, 900)),
                           damping=float(rng.uniform(0, 9)), clamp_active=bool((seed + k) % 2), band=BANDS[(seed + k) % 5],
                           ratio=ratio, commanded=0.0, in_band_time_s=0.0, at_limit=False, source="table")
    return StiffnessState(part, 1.0, bool(seed % 2), 1e-3, spring(0), spring(1), np.zeros(3), np.zeros(3),
                          hard_to_assemble=bool(seed % 3 == 1), commanded_displacement_m=float(rng.uniform(0, 0.1)),
                          mass_class=int(rng.integers(-12, 4)))


def rclpy_stiffness_state(sec: int, nanosec: int, frame_id: str, state: StiffnessState | None, force_world_n: np.ndarray,
                          torque_world_nm: np.ndarray) -> StiffnessStateMsg:
    """The same state built field by field as an rclpy message object (nothing held: ``state`` None)."""
    codes = {"not_evaluated": StiffnessStateMsg.BAND_NOT_EVALUATED, "below": StiffnessStateMsg.BAND_BELOW,
             "in": StiffnessStateMsg.BAND_IN, "above": StiffnessStateMsg.BAND_ABOVE,
             "wrong_direction": StiffnessStateMsg.BAND_WRONG_DIRECTION}
    message = StiffnessStateMsg()
    message.header.stamp, message.header.frame_id = Time(sec=sec, nanosec=nanosec), frame_id
    message.displacement_ratio = message.rotation_ratio = math.nan
    if state is not None:
        message.part, message.grasped, message.constrained = state.part_name, True, state.constrained
        message.mass_class = state.mass_class
        message.force_stiffness_n_per_m = state.force.stiffness_used
        message.torque_stiffness_nm_per_rad = state.torque.stiffness_used
        message.force_damping_n_s_per_m = state.force.damping
        message.torque_damping_nm_s_per_rad = state.torque.damping
        message.clamp_active = state.force.clamp_active or state.torque.clamp_active
        message.displacement_ratio, message.rotation_ratio = state.force.ratio, state.torque.ratio
        message.band, message.rotation_band = codes[state.force.band], codes[state.torque.band]
        message.commanded_displacement_m = state.commanded_displacement_m
        message.force_n = float(np.linalg.norm(force_world_n))
        message.torque_nm = float(np.linalg.norm(torque_world_nm))
        message.hard_to_assemble = state.hard_to_assemble
    return message


def same_message_nan_equal(a, b) -> bool:
    """rclpy's message equality, with NaN fields equal to NaN fields (the ratios not evaluated)."""
    for field in a.get_fields_and_field_types():
        x, y = getattr(a, field), getattr(b, field)
        if isinstance(x, float) and math.isnan(x) and isinstance(y, float) and math.isnan(y):
            continue
        if x != y:
            return False
    return True


@pytest.mark.parametrize("part", [name for name in PART_NAMES if name])
def test_a_stiffness_state_is_the_bytes_rclpy_writes_and_reads_back_as_the_same_message(part) -> None:
    encoder = StiffnessStateEncoder("scene")
    force_world_n, torque_world_nm = np.array([1.5, -2.0, 9.81]), np.array([0.01, 0.0, -0.3])
    for seed in range(6):  # every band, NaN ratios, clamps, negative mass classes; the cached struct used again
        state = stiffness_state(part, seed)
        force_n, torque_nm = float(np.linalg.norm(force_world_n)), float(np.linalg.norm(torque_world_nm))
        data = encoder.encode(3, 4 + seed, state, force_n, torque_nm)
        reference = rclpy_stiffness_state(3, 4 + seed, "scene", state, force_world_n, torque_world_nm)
        assert same_bytes_but_padding(data, serialize_message(reference), encoder.padding_mask(part))
        assert same_message_nan_equal(deserialize_message(data, StiffnessStateMsg), reference)
    nothing = encoder.encode(3, 4, None, 0.0, 0.0)  # nothing held
    reference = rclpy_stiffness_state(3, 4, "scene", None, np.zeros(3), np.zeros(3))
    assert same_bytes_but_padding(nothing, serialize_message(reference), encoder.padding_mask(""))
    assert same_message_nan_equal(deserialize_message(nothing, StiffnessStateMsg), reference)


def test_rosbags_reads_a_spring_as_the_interface_defines_it() -> None:
    typestore = get_typestore(Stores.ROS2_JAZZY)
    typestore.register(get_types_from_msg((MSG_DIR / "HandSpring.msg").read_text(), "virdas_msgs/msg/HandSpring"))
    values = spring_values(4)
    data = encoded_spring(HandSpringEncoder("scene"), 1, 2, "peg", values)
    decoded = typestore.deserialize_cdr(data, "virdas_msgs/msg/HandSpring")
    assert (decoded.header.stamp.sec, decoded.header.frame_id, decoded.part, decoded.geometric) == (1, "scene", "peg", False)
    assert [decoded.part_orientation.x, decoded.part_orientation.y, decoded.part_orientation.z,
            decoded.part_orientation.w] == values["part_quat_xyzw"].tolist()
    assert decoded.torque_damping_nm_s_per_rad == values["torque_damping_nm_s_per_rad"]
    assert (decoded.part_state_stamp.sec, decoded.part_state_stamp.nanosec) == values["part_state_stamp"]
