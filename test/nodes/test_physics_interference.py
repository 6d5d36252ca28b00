"""The physics node in geometric mode: a hand spring that pushes the peg into the block stops it at contact,
with one interference event."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from virdas_msgs.msg import AssemblyEvent, HandSpring, PartStateArray
from virdas_ros.nodes.physics import PhysicsNode
from virdas_ros.ros.conversions import seconds_to_time
from virdas_ros.ros.topics import ASSEMBLY_EVENTS, CLOCK, EVENT_QOS, HAND_SPRING, PART_STATES, STREAM_QOS

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "peg_in_hole.yaml"
PEG_RADIUS_M = 0.005
BLOCK_SIDE_X_M = 0.030  # the block's +x face


def geometric_spring(part: str, stamp_s: float, target_m) -> HandSpring:
    """What the stiffness controller sends in geometric mode: the target pose itself, no damping, no weight."""
    message = HandSpring()
    message.header.stamp, message.header.frame_id = seconds_to_time(stamp_s), "world"
    message.part = part
    message.target_position.x, message.target_position.y, message.target_position.z = (float(v) for v in target_m)
    message.target_orientation.w = 1.0
    message.force_stiffness_n_per_m, message.torque_stiffness_nm_per_rad = 100.0, 1.0
    message.geometric = True
    return message


def run_pushing(ros_graph, **parameters):
    """The peg (standing 50 mm from the block's centre) pushed 30 mm towards it for 0.8 s: 15 mm into
    the block if nothing stopped it. Returns the node, the peg's published x [m] and the events."""
    overrides = [Parameter("scene", value=str(SCENE)), Parameter("mode", value="geometric"),
                 Parameter("use_clock_lockstep", value=True)]
    overrides += [Parameter(name, value=value) for name, value in parameters.items()]
    node = ros_graph.add_node(PhysicsNode(context=ros_graph.context, parameter_overrides=overrides))
    helper = ros_graph.create_node("helper")
    clock = helper.create_publisher(Clock, CLOCK, 10)
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    events, states = [], []
    helper.create_subscription(AssemblyEvent, ASSEMBLY_EVENTS, events.append, EVENT_QOS)
    helper.create_subscription(PartStateArray, PART_STATES, states.append, STREAM_QOS)
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0 and springs.get_subscription_count() > 0
                                and node.event_publisher.get_subscription_count() > 0
                                and node.state_publisher.get_subscription_count() > 0)
    start_m = node.engine.com2world("peg")[:3, 3].copy()
    target_m = start_m - np.array([0.030, 0.0, 0.0])
    clock.publish(Clock(clock=seconds_to_time(0.0)))
    assert ros_graph.spin_until(lambda: node.clock.started, 5.0)
    for k in range(1, 81):  # a spring per 10 ms hand pose, as the controller sends them
        springs.publish(geometric_spring("peg", 0.01 * (k - 1), target_m))
        assert ros_graph.spin_until(lambda: node.springs and node.springs["peg"][0].stamp_s == pytest.approx(0.01 * (k - 1)), 5.0)
        clock.publish(Clock(clock=seconds_to_time(0.01 * k)))
        assert ros_graph.spin_until(lambda: node.engine.time >= 0.01 * k - 1e-9, 5.0)
    assert ros_graph.spin_until(lambda: states and states[-1].header.stamp.nanosec == pytest.approx(0.8e9, abs=1e3), 5.0)
    peg_x_m = np.array([next(p.pose.position.x for p in message.parts if p.name == "peg") for message in states])
    return node, peg_x_m, events


def test_the_hand_pushing_the_peg_into_the_block_stops_it_at_contact_with_one_interference_event(ros_graph):
    node, peg_x_m, events = run_pushing(ros_graph)
    # never more than 0.5 mm inside the block, in every state published; and at contact, not short of it
    overlap_m = BLOCK_SIDE_X_M - (peg_x_m - PEG_RADIUS_M)
    assert overlap_m.max() <= 0.5e-3
    assert overlap_m[-1] >= -0.05e-3
    peg = node.engine.com2world("peg")
    assert node.engine.penetration("peg", peg[:3, 3], [0.0, 0.0, 0.0, 1.0]).get("block", 0.0) <= 0.5e-3
    # one event for the whole push (blocked at every step for about 0.4 s), naming both parts and the depth asked
    assert ros_graph.spin_until(lambda: any(e.kind == AssemblyEvent.KIND_INTERFERENCE for e in events), 5.0)
    interference = [e for e in events if e.kind == AssemblyEvent.KIND_INTERFERENCE]
    assert len(interference) == 1
    event = interference[0]
    assert list(event.parts) == ["peg", "block"] and event.source == "physics"
    # the hand asks for the peg 15 mm past the block's face: Bullet's depth of that pose is millimetres
    assert 5e-3 < event.value < 20e-3
    assert "into 'block'" in event.message
    assert not [e for e in events if e.kind in (AssemblyEvent.KIND_ROLLBACK, AssemblyEvent.KIND_REJECTED_INPUT)]


def test_with_interference_off_the_peg_goes_into_the_block_and_nothing_is_reported(ros_graph):
    _, peg_x_m, events = run_pushing(ros_graph, interference=False)
    assert BLOCK_SIDE_X_M - (peg_x_m[-1] - PEG_RADIUS_M) > 10e-3
    assert not [e for e in events if e.kind == AssemblyEvent.KIND_INTERFERENCE]
