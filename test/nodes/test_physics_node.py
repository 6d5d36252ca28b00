"""The physics node in-process: states, wrenches, joint specs, lockstep /clock, and rejected bad input."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.time import Time
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from virdas_msgs.msg import AssemblyEvent, ContactConstraintArray, HandWrench, JointSpec, JointSpecArray, PartStateArray
from virdas_ros.core.errors import InputError
from virdas_ros.nodes.physics import PhysicsNode
from virdas_ros.physics.checkpoint import scene_digest
from virdas_ros.ros.cdr import header_stamp
from virdas_ros.ros.conversions import seconds_to_time as _stamp
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS, CLOCK, HAND_WRENCH, JOINT_SPECS, LATCHED_QOS, PART_CONTACTS, PART_STATES, STREAM_QOS,
)

SCENES = Path(__file__).resolve().parents[2] / "scenes"


def physics_node(graph, scene: str = "hinge_slider", **parameters) -> PhysicsNode:
    overrides = [Parameter("scene", value=str(SCENES / f"{scene}.yaml"))]
    overrides += [Parameter(name, value=value) for name, value in parameters.items()]
    return graph.add_node(PhysicsNode(context=graph.context, parameter_overrides=overrides))


def listen(graph, node, message_type, topic, qos=STREAM_QOS):
    received = []
    node.create_subscription(message_type, topic, received.append, qos)
    return received


def wrench(part: str, fx: float = 0.0, fy: float = 0.0, fz: float = 0.0) -> HandWrench:
    message = HandWrench(part=part)
    message.header.frame_id = "world"
    message.wrench.force.x, message.wrench.force.y, message.wrench.force.z = fx, fy, fz
    return message


def test_lockstep_steps_to_the_clock_and_a_wrench_moves_the_slider(ros_graph):
    node = physics_node(ros_graph, use_clock_lockstep=True)
    helper = ros_graph.create_node("helper")
    states = listen(ros_graph, helper, PartStateArray, PART_STATES)
    clock = helper.create_publisher(Clock, CLOCK, 10)
    wrenches = helper.create_publisher(HandWrench, HAND_WRENCH, STREAM_QOS)
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0 and wrenches.get_subscription_count() > 0)
    x_start = node.engine.com2world("slider")[0, 3]
    for k in range(1, 6):
        wrenches.publish(wrench("slider", fx=1.0))
        ros_graph.spin_until(lambda: "slider" in node.wrenches, 2.0)
        clock.publish(Clock(clock=_stamp(0.02 * k)))
        # States come on the publish grid (every 10 ms at the default 100 Hz), up to the clock.
        assert ros_graph.spin_until(lambda: states and Time.from_msg(states[-1].header.stamp).nanoseconds
                                    == round(0.02 * k * 1e9), 5.0)
    assert states[-1].header.stamp.sec == 0 and states[-1].header.stamp.nanosec == pytest.approx(1e8, abs=1)
    slider = next(p for p in states[-1].parts if p.name == "slider")
    assert slider.grasped and slider.constrained
    assert slider.pose.position.x > x_start + 1e-4
    assert node.engine.time == pytest.approx(0.1)


def test_bad_wrenches_are_rejected_with_events_and_nothing_else_changes(ros_graph):
    node = physics_node(ros_graph, use_clock_lockstep=True)
    helper = ros_graph.create_node("helper")
    events = listen(ros_graph, helper, AssemblyEvent, ASSEMBLY_EVENTS)
    wrenches = helper.create_publisher(HandWrench, HAND_WRENCH, STREAM_QOS)
    assert ros_graph.spin_until(
        lambda: wrenches.get_subscription_count() > 0 and node.event_publisher.get_subscription_count() > 0)
    wrenches.publish(wrench("slider", fx=math.nan))
    wrenches.publish(wrench("ghost", fx=1.0))
    assert ros_graph.spin_until(lambda: len(events) >= 2)
    assert all(e.kind == AssemblyEvent.KIND_REJECTED_INPUT for e in events)
    assert "non-finite" in events[0].message and events[0].parts == ["slider"]
    assert "unknown part 'ghost'" in events[1].message
    assert node.wrenches == {}


def test_joint_specs_are_applied_and_an_unknown_part_is_rejected(ros_graph):
    node = physics_node(ros_graph, use_clock_lockstep=True)
    helper = ros_graph.create_node("helper")
    events = listen(ros_graph, helper, AssemblyEvent, ASSEMBLY_EVENTS)
    specs = helper.create_publisher(JointSpecArray, JOINT_SPECS, LATCHED_QOS)
    good = JointSpec(name="rail__slider", type="prismatic", parent="rail", child="slider")
    good.axis_point.x, good.axis_point.y, good.axis_point.z = 0.03, -0.03, 0.02
    good.axis_direction.x = 1.0
    good.translation_lower_m, good.translation_upper_m = -math.inf, 0.04  # one-sided stroke
    good.rotation_lower_rad, good.rotation_upper_rad = -math.inf, math.inf  # unlimited
    bad = JointSpec(name="ghost__door", type="revolute", parent="ghost", child="door")
    bad.axis_direction.z = 1.0
    specs.publish(JointSpecArray(joints=[good, bad]))
    assert ros_graph.spin_until(lambda: len(events) >= 2 and set(node.engine.joints) == {"rail__slider"}, 5.0)
    assert [event.kind for event in events[:2]] == [AssemblyEvent.KIND_REJECTED_INPUT] * 2
    # The scene declares the slider's stroke at +-50 mm: the spec's open lower side is bounded by it.
    assert "joint 'rail__slider': the spec's rotation [-inf, inf] deg, translation [-inf, 40] mm is wider than " \
           "the scene declares; applying rotation [-inf, inf] deg, translation [-50, 40] mm" in events[0].message
    assert "joint 'ghost__door': unknown parent part 'ghost'" in events[1].message
    assert node.engine.joints["rail__slider"].translation_range_m == pytest.approx((-0.05, 0.04), rel=1e-12)
    assert node.engine.joints["rail__slider"].rotation_range_rad is None


def test_a_spec_whose_range_contradicts_the_scene_is_refused_and_the_joint_kept(ros_graph):
    node = physics_node(ros_graph, use_clock_lockstep=True)
    helper = ros_graph.create_node("helper")
    events = listen(ros_graph, helper, AssemblyEvent, ASSEMBLY_EVENTS)
    specs = helper.create_publisher(JointSpecArray, JOINT_SPECS, LATCHED_QOS)
    before = dict(node.engine.joints)
    beyond = JointSpec(name="rail__slider", type="prismatic", parent="rail", child="slider")
    beyond.axis_point.x, beyond.axis_point.y, beyond.axis_point.z = 0.03, -0.03, 0.02
    beyond.axis_direction.x = 1.0
    beyond.translation_lower_m, beyond.translation_upper_m = 0.06, 0.08  # beyond the scene's +-50 mm stroke
    beyond.rotation_lower_rad, beyond.rotation_upper_rad = -math.inf, math.inf
    specs.publish(JointSpecArray(joints=[beyond]))
    assert ros_graph.spin_until(lambda: events, 5.0)
    assert events[0].kind == AssemblyEvent.KIND_REJECTED_INPUT
    assert events[0].message == ("rejected: joint 'rail__slider': translation range [60, 80] mm does not overlap the "
                                 "scene's [-50, 50] mm; the joint is kept as it was")
    assert node.engine.joints["rail__slider"] is before["rail__slider"]


def test_free_running_publishes_states_and_contacts(ros_graph):
    node = physics_node(ros_graph, scene="peg_in_hole", rate_hz=500.0, publish_rate_hz=50.0)
    helper = ros_graph.create_node("helper")
    states = listen(ros_graph, helper, PartStateArray, PART_STATES)
    contacts = listen(ros_graph, helper, ContactConstraintArray, PART_CONTACTS)
    assert ros_graph.spin_until(lambda: len(states) >= 3 and contacts, 10.0)
    assert {c.master for c in contacts[-1].contacts} | {c.slave for c in contacts[-1].contacts} <= {"block", "peg", "world"}
    assert [p.name for p in states[-1].parts] == ["block", "peg"]
    assert node.engine.time > 0.0


def test_bad_parameters_raise_input_errors(ros_graph):
    with pytest.raises(InputError, match="parameter scene"):
        ros_graph.add_node(PhysicsNode(context=ros_graph.context))
    with pytest.raises(InputError, match="parameter mode"):
        physics_node(ros_graph, mode="magic")
    with pytest.raises(InputError, match="exclude each other"):
        physics_node(ros_graph, use_clock_lockstep=True, publish_clock=True)


def remove_node(graph, node) -> None:
    graph.executor.remove_node(node)
    graph.nodes.remove(node)
    node.destroy_node()


def test_a_restarted_physics_node_resumes_from_its_checkpoint(ros_graph, tmp_path):
    checkpoint = tmp_path / "physics.checkpoint.json"
    options = {"use_clock_lockstep": True, "checkpoint_file": str(checkpoint), "checkpoint_period_s": 1e-3}
    first = physics_node(ros_graph, **options)
    x_scene = first.engine.com2world("slider")[0, 3]
    helper = ros_graph.create_node("helper")
    states = listen(ros_graph, helper, PartStateArray, PART_STATES)
    clock = helper.create_publisher(Clock, CLOCK, 10)
    wrenches = helper.create_publisher(HandWrench, HAND_WRENCH, STREAM_QOS)
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0 and wrenches.get_subscription_count() > 0)
    for k in range(1, 11):
        wrenches.publish(wrench("slider", fx=2.0))
        ros_graph.spin_until(lambda: "slider" in first.wrenches, 2.0)
        clock.publish(Clock(clock=_stamp(0.02 * k)))
        assert ros_graph.spin_until(lambda: first.engine.time >= 0.02 * k - 1e-9, 5.0)
    ros_graph.spin_until(lambda: first.checkpoints.last_write_monotonic_s > 0 and checkpoint.exists(), 5.0)
    first.checkpoints.last_write_monotonic_s = -math.inf  # take one at exactly the last step: the test compares to it
    first.maybe_checkpoint()
    killed = first.engine.get_state()
    steps, joints = first.steps_done, set(first.engine.joints)
    last_stamp_ns = Time.from_msg(states[-1].header.stamp).nanoseconds
    x_killed = first.engine.part2world("slider")[0, 3]
    assert x_killed > x_scene + 1e-3  # the slider moved before the "crash"
    remove_node(ros_graph, first)

    second = physics_node(ros_graph, **options)
    resumed = second.engine.get_state()
    assert resumed.time_s == pytest.approx(killed.time_s) and second.steps_done == steps
    # Exact: the checkpoint's JSON keeps every float (repr round trip), so the resumed state is the saved one.
    np.testing.assert_array_equal(resumed.positions_m, killed.positions_m)
    np.testing.assert_array_equal(resumed.linear_m_s, killed.linear_m_s)
    assert set(second.engine.joints) == joints
    # It holds the simulation until the hand wrench is back (a held part must not fall meanwhile),
    # then the session's clock goes on: the next tick continues the simulation, and the stamps with it.
    assert second.holding_for_resume()
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0 and wrenches.get_subscription_count() > 0)
    wrenches.publish(wrench("slider", fx=2.0))
    assert ros_graph.spin_until(lambda: not second.holding_for_resume() and "slider" in second.wrenches)
    count = len(states)
    clock.publish(Clock(clock=_stamp(0.22)))
    assert ros_graph.spin_until(lambda: len(states) > count and second.engine.time >= 0.22 - 1e-9, 5.0)
    assert Time.from_msg(states[count].header.stamp).nanoseconds > last_stamp_ns
    moved_on = next(p for p in states[-1].parts if p.name == "slider")
    assert moved_on.pose.position.x == pytest.approx(second.engine.part2world("slider")[0, 3])
    assert abs(moved_on.pose.position.x - x_killed) < 2e-3  # on from where it was, not from the scene


@pytest.mark.parametrize("why", ["too old", "another scene", "damaged"])
def test_an_unusable_checkpoint_is_reported_and_the_node_starts_from_the_scene(ros_graph, tmp_path, why):
    checkpoint = tmp_path / "physics.checkpoint.json"
    first = physics_node(ros_graph, use_clock_lockstep=True, checkpoint_file=str(checkpoint))
    state = first.engine.get_state()
    shifted = type(state)(5.0, state.names, state.positions_m + 0.01, state.quaternions_xyzw, state.linear_m_s,
                          state.angular_rad_s)
    first.engine.set_state(shifted)
    first.maybe_checkpoint()
    remove_node(ros_graph, first)
    options = {"use_clock_lockstep": True, "checkpoint_file": str(checkpoint)}
    if why == "too old":
        options["checkpoint_max_age_s"] = 0.0
    elif why == "another scene":
        checkpoint.write_text(checkpoint.read_text().replace(scene_digest(SCENES / "hinge_slider.yaml"), "0" * 64))
    else:
        checkpoint.write_text(checkpoint.read_text()[:100])
    second = physics_node(ros_graph, **options)
    assert second.engine.time == pytest.approx(0.0, abs=1e-12) and second.steps_done == 0
    np.testing.assert_allclose(second.engine.get_state().positions_m, state.positions_m, rtol=0, atol=1e-12)


def test_a_resumed_node_without_a_hand_wrench_goes_on_after_resume_wait(ros_graph, tmp_path):
    checkpoint = tmp_path / "physics.checkpoint.json"
    first = physics_node(ros_graph, use_clock_lockstep=True, checkpoint_file=str(checkpoint))
    first.maybe_checkpoint()
    remove_node(ros_graph, first)
    second = physics_node(ros_graph, use_clock_lockstep=True, checkpoint_file=str(checkpoint), resume_wait_s=0.3)
    helper = ros_graph.create_node("helper")
    clock = helper.create_publisher(Clock, CLOCK, 10)
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0)
    clock.publish(Clock(clock=_stamp(1.0)))
    assert ros_graph.spin_until(lambda: not second.holding_for_resume(), 5.0)
    # The clock time spent holding is not caught up: the simulation goes on from the next tick.
    clock.publish(Clock(clock=_stamp(1.05)))
    assert ros_graph.spin_until(lambda: second.engine.time >= 0.05 - 1e-9, 5.0)
    assert second.engine.time < 0.06


def test_a_clock_jump_far_ahead_is_skipped_with_an_event_not_stepped(ros_graph):
    node = physics_node(ros_graph, use_clock_lockstep=True)
    helper = ros_graph.create_node("helper")
    events = listen(ros_graph, helper, AssemblyEvent, ASSEMBLY_EVENTS)
    states = listen(ros_graph, helper, PartStateArray, PART_STATES)
    clock = helper.create_publisher(Clock, CLOCK, 10)
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0 and node.event_publisher.get_subscription_count() > 0)
    clock.publish(Clock(clock=_stamp(0.1)))
    assert ros_graph.spin_until(lambda: node.engine.time >= 0.1 - 1e-9)
    jump_s = 1.0e5  # a corrupt clock: stepping to it at 1 kHz would take about a day
    clock.publish(Clock(clock=_stamp(jump_s)))
    assert ros_graph.spin_until(lambda: events)
    assert events[0].kind == AssemblyEvent.KIND_REJECTED_INPUT and "jumped" in events[0].message
    assert node.engine.time == pytest.approx(0.1)
    # The simulation goes on from the new time, a tick at a time.
    clock.publish(Clock(clock=_stamp(jump_s + 0.05)))
    newest_ns = lambda: max(Time.from_msg(m.header.stamp).nanoseconds for m in states) if states else 0  # noqa: E731
    assert ros_graph.spin_until(lambda: node.engine.time >= 0.15 - 1e-9 and newest_ns() >= jump_s * 1e9)
    assert ros_graph.spin_until(lambda: newest_ns() == pytest.approx((jump_s + 0.05) * 1e9, abs=2e6))


def hand_spring(part: str, stamp_s: float, target_m, stiffness: float = 50.0, damping: float = 1.5,
                carried_n=(0.0, 0.0, 0.0)):
    from virdas_msgs.msg import HandSpring

    message = HandSpring()
    message.header.stamp, message.header.frame_id = _stamp(stamp_s), "world"
    message.part = part
    message.target_position.x, message.target_position.y, message.target_position.z = (float(v) for v in target_m)
    message.target_orientation.w = 1.0
    message.force_stiffness_n_per_m, message.force_damping_n_s_per_m = stiffness, damping
    message.torque_stiffness_nm_per_rad, message.torque_damping_nm_s_per_rad = 1e-4, 1e-6
    message.carried_force.x, message.carried_force.y, message.carried_force.z = (float(v) for v in carried_n)
    return message


def test_the_hand_spring_is_evaluated_at_every_step_and_lets_go_when_it_is_old(ros_graph):
    """A spring with its target 20 mm above the peg: the physics pulls the peg there on its own
    state (the wrench that comes with it is ignored), and once the spring is older than
    spring_timeout_s the peg gets no hand force and falls back."""
    from virdas_msgs.msg import HandSpring

    from virdas_ros.ros.topics import HAND_SPRING

    node = physics_node(ros_graph, scene="peg_in_hole", use_clock_lockstep=True, spring_timeout_s=0.25)
    helper = ros_graph.create_node("helper")
    clock = helper.create_publisher(Clock, CLOCK, 10)
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    wrenches = helper.create_publisher(HandWrench, HAND_WRENCH, STREAM_QOS)
    events = listen(ros_graph, helper, AssemblyEvent, ASSEMBLY_EVENTS)
    assert ros_graph.spin_until(lambda: clock.get_subscription_count() > 0 and springs.get_subscription_count() > 0
                                and wrenches.get_subscription_count() > 0
                                and node.event_publisher.get_subscription_count() > 0)
    mass_kg = next(p.mass_kg for p in node.scene.parts if p.name == "peg")
    start_m = node.engine.com2world("peg")[:3, 3].copy()
    target_m = start_m + np.array([0.0, 0.0, 0.02])
    clock.publish(Clock(clock=_stamp(0.0)))
    assert ros_graph.spin_until(lambda: node.clock.started, 5.0)
    for k in range(1, 101):  # 1 s, a spring every 10 ms as the controller sends one per hand pose
        springs.publish(hand_spring("peg", 0.01 * (k - 1), target_m, carried_n=(0.0, 0.0, 9.81 * mass_kg)))
        wrenches.publish(wrench("peg", fx=5.0))  # the viewers' copy: not applied once a spring has come
        assert ros_graph.spin_until(lambda: node.springs and node.springs["peg"][0].stamp_s == pytest.approx(0.01 * (k - 1)), 5.0)
        clock.publish(Clock(clock=_stamp(0.01 * k)))
        assert ros_graph.spin_until(lambda: node.engine.time >= 0.01 * k - 1e-9, 5.0)
    held_m = node.engine.com2world("peg")[:3, 3].copy()
    assert np.linalg.norm(held_m - target_m) < 5e-4, held_m - target_m
    # a bad spring is one event and changes nothing
    springs.publish(hand_spring("peg", 1.0, (math.nan, 0.0, 0.0)))
    assert ros_graph.spin_until(lambda: any(e.kind == AssemblyEvent.KIND_REJECTED_INPUT for e in events), 5.0)
    assert "target position" in events[-1].message
    # no spring any more: after spring_timeout_s the peg falls
    for k in range(101, 151):
        clock.publish(Clock(clock=_stamp(0.01 * k)))
        assert ros_graph.spin_until(lambda: node.engine.time >= 0.01 * k - 1e-9, 5.0)
    assert "peg" not in node.springs
    assert node.engine.com2world("peg")[2, 3] < held_m[2] - 0.005


def test_a_physics_that_cannot_keep_real_time_says_so_once_with_the_factor_it_reaches(ros_graph):
    """One step per 10 ms tick where ten are due: the node runs at about a tenth of real time whatever
    the machine (a late timer only lowers it), and tells it with one event, not one per tick."""
    node = physics_node(ros_graph, scene="peg_in_hole", max_steps_per_tick=1)
    node.pace.measure_s = 0.5
    helper = ros_graph.create_node("helper")
    events = listen(ros_graph, helper, AssemblyEvent, ASSEMBLY_EVENTS, qos=10)
    behind = lambda: [e for e in events if e.kind == AssemblyEvent.KIND_BEHIND_REAL_TIME]  # noqa: E731
    assert ros_graph.spin_until(lambda: behind(), 15.0)
    engine_time_s = node.engine.time
    ros_graph.spin_until(lambda: node.engine.time >= engine_time_s + 0.15, 15.0)  # 1.5 s of ticks or more
    assert len(behind()) == 1
    event = behind()[0]
    assert 0.0 < event.value <= 0.15 and event.source == "physics"
    assert f"{event.value:.2f} of real time" in event.message
    assert node.pace.in_slow_spell and node.steps_behind > 0


def test_contact_records_carry_the_scene_pair_values_bullet_applies(ros_graph, tmp_path):
    import yaml

    data = yaml.safe_load((SCENES / "peg_in_hole.yaml").read_text(encoding="utf-8"))
    for part in data["parts"]:
        part["mesh"] = str(SCENES / part["mesh"])
    data["contact_pairs"] = [{"a": "peg", "b": "world", "friction": 0.15, "restitution": 0.2}]
    scene = tmp_path / "paired.yaml"
    scene.write_text(yaml.safe_dump(data), encoding="utf-8")
    node = ros_graph.add_node(PhysicsNode(context=ros_graph.context, parameter_overrides=[
        Parameter("scene", value=str(scene)), Parameter("rate_hz", value=500.0), Parameter("publish_rate_hz", value=50.0)]))
    helper = ros_graph.create_node("helper")
    contacts = listen(ros_graph, helper, ContactConstraintArray, PART_CONTACTS)
    assert ros_graph.spin_until(lambda: contacts and contacts[-1].contacts, 10.0)
    records = contacts[-1].contacts
    assert {(c.master, c.slave) for c in records} <= {("peg", "world"), ("world", "peg")}
    for record in records:  # the pair's values, not the parts' (peg 0.3 x ground 0.6, restitution 0 x 0)
        assert record.friction_model == record.FRICTION_COULOMB
        assert record.friction_coefficient == pytest.approx(0.15, rel=1e-6)
        assert record.restitution == pytest.approx(0.2, rel=1e-6)
    assert node.engine.pair_surface("peg", "world") == pytest.approx((2, 0.15, 0.2), rel=1e-6)


def test_springs_that_queue_up_are_taken_together_and_the_newest_is_evaluated(ros_graph, monkeypatch):
    """A burst of springs (a physics busy stepping while the controller sends one per hand pose) is
    taken in a few callbacks, not one per spring: one per wake-up let the queue grow to seconds."""
    from virdas_msgs.msg import HandSpring

    from virdas_ros.ros.topics import HAND_SPRING

    from virdas_ros.ros import subscriptions

    callbacks = []  # each callback takes what waits behind its message once
    take_waiting = subscriptions.take_waiting

    def counted(subscription, *args):
        callbacks.append(subscription.topic_name)
        return take_waiting(subscription, *args)
    monkeypatch.setattr(subscriptions, "take_waiting", counted)
    node = physics_node(ros_graph, scene="peg_in_hole", use_clock_lockstep=True)
    helper = ros_graph.create_node("helper")
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    assert ros_graph.spin_until(lambda: springs.get_subscription_count() > 0)
    handled = []
    on_spring_data = node.on_spring_data
    node.on_spring_data = lambda data: (handled.append(header_stamp(data)), on_spring_data(data))
    target_m = node.engine.com2world("peg")[:3, 3] + np.array([0.0, 0.0, 0.02])
    count = 200
    for k in range(count):
        springs.publish(hand_spring("peg", 0.01 * k, target_m))
    newest_s = 0.01 * (count - 1)
    assert ros_graph.spin_until(lambda: node.springs and node.springs["peg"][0].stamp_s == pytest.approx(newest_s), 10.0)
    assert len(handled) == count  # every spring is checked, in order
    handled_ns = [sec * 1_000_000_000 + nanosec for sec, nanosec in handled]
    assert handled_ns == sorted(handled_ns)
    assert 0 < callbacks.count(HAND_SPRING) < count


def test_a_spring_whose_bytes_are_not_a_spring_is_one_rejection_and_the_next_spring_holds(ros_graph):
    from virdas_msgs.msg import HandSpring

    from virdas_ros.ros.topics import HAND_SPRING

    node = physics_node(ros_graph, scene="peg_in_hole", use_clock_lockstep=True)
    helper = ros_graph.create_node("helper")
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    events = listen(ros_graph, helper, AssemblyEvent, ASSEMBLY_EVENTS)
    assert ros_graph.spin_until(lambda: springs.get_subscription_count() > 0
                                and node.event_publisher.get_subscription_count() > 0)
    springs.publish(b"\x00\x01\x00\x00" + bytes(16))  # CDR, but cut short
    assert ros_graph.spin_until(lambda: any(e.kind == AssemblyEvent.KIND_REJECTED_INPUT for e in events), 5.0)
    assert "not a HandSpring" in events[-1].message and not node.springs
    springs.publish(hand_spring("peg", 0.0, node.engine.com2world("peg")[:3, 3]))
    assert ros_graph.spin_until(lambda: "peg" in node.springs, 5.0)


@pytest.mark.parametrize("mode", ["physical", "geometric"])
def test_once_a_spring_has_come_the_wrench_copy_and_the_stiffness_state_are_not_even_deserialized(ros_graph, mode):
    """Before any spring the wrench is the input and the stiffness state gives geometric mode its stiffness; after
    one, the wrench is the viewers' copy (not deserialized) and so is the stiffness state, except in geometric mode."""
    from virdas_msgs.msg import HandSpring, StiffnessState

    from virdas_ros.ros.topics import HAND_SPRING, STIFFNESS_STATE

    node = physics_node(ros_graph, scene="peg_in_hole", use_clock_lockstep=True, mode=mode)
    handled = {"handle_wrench": 0, "on_stiffness_state": 0}
    def counting(name: str):
        method = getattr(node, name)

        def counted(message) -> None:
            handled[name] += 1
            method(message)
        return counted
    for name in handled:
        setattr(node, name, counting(name))
    helper = ros_graph.create_node("helper")
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    wrenches = helper.create_publisher(HandWrench, HAND_WRENCH, STREAM_QOS)
    states = helper.create_publisher(StiffnessState, STIFFNESS_STATE, STREAM_QOS)
    assert ros_graph.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (springs, wrenches, states)))
    wrenches.publish(wrench("peg", fx=1.0))
    states.publish(StiffnessState(grasped=True, force_stiffness_n_per_m=321.0, torque_stiffness_nm_per_rad=2.0))
    assert ros_graph.spin_until(lambda: handled == {"handle_wrench": 1, "on_stiffness_state": 1}, 5.0)
    assert node.hand.geometric_stiffness == (321.0, 2.0) and "peg" in node.wrenches
    springs.publish(hand_spring("peg", 0.0, node.engine.com2world("peg")[:3, 3]))
    assert ros_graph.spin_until(lambda: node.springs, 5.0)
    for k in range(5):
        wrenches.publish(wrench("peg", fx=2.0))
        states.publish(StiffnessState(grasped=True, force_stiffness_n_per_m=400.0 + k, torque_stiffness_nm_per_rad=3.0))
    newest = (404.0, 3.0) if mode == "geometric" else (321.0, 2.0)
    if mode == "geometric":
        assert ros_graph.spin_until(lambda: node.hand.geometric_stiffness == newest, 5.0)
    springs.publish(hand_spring("peg", 0.01, node.engine.com2world("peg")[:3, 3]))
    assert ros_graph.spin_until(lambda: node.springs["peg"][0].stamp_s == pytest.approx(0.01), 5.0)
    assert handled["handle_wrench"] == 1
    assert handled["on_stiffness_state"] == (6 if mode == "geometric" else 1)
    assert node.hand.geometric_stiffness == newest


@pytest.mark.parametrize(("publish_rate_hz", "step_on_spring"), [(1000.0, True), (1000.0, False), (100.0, True), (100.0, False)])
def test_a_new_spring_takes_the_steps_due_at_once_publishes_their_state_and_leads_the_wall_clock_by_a_step_at_most(
        ros_graph, publish_rate_hz, step_on_spring):
    """On the wall clock a spring's callback takes the steps due (at a 100 Hz publish rate, those since the last
    tick) and the next one if it is due within a step, and publishes the state at once (the tick would have done so
    up to a publish period later): afterwards the simulation is level with the wall time the spring was sent at and
    never more than one step ahead. With step_on_spring false only the ticks step."""
    from virdas_msgs.msg import HandSpring

    from virdas_ros.ros.topics import HAND_SPRING

    node = physics_node(ros_graph, scene="peg_in_hole", publish_rate_hz=publish_rate_hz, step_on_spring=step_on_spring)
    helper = ros_graph.create_node("helper")
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    states = listen(ros_graph, helper, PartStateArray, PART_STATES)
    assert ros_graph.spin_until(lambda: len(states) >= 2 and springs.get_subscription_count() > 0, 10.0)
    for timer in node.timers:  # from here on only the springs' callbacks can step
        timer.cancel()
    timestep_s = node.engine.timestep
    steps_since_tick = 0 if publish_rate_hz == 1000.0 else 4  # due when the spring is sent
    target_m = node.engine.com2world("peg")[:3, 3] + np.array([0.0, 0.0, 0.002])
    answered_ns = []
    for k in range(20):
        node.clock.wall_start_s = time.monotonic() - (node.steps_done + steps_since_tick) * timestep_s
        steps_before = node.steps_done
        sent_s = time.monotonic()
        springs.publish(hand_spring("peg", 0.01 * k, target_m))
        assert ros_graph.spin_until(lambda: node.springs and node.springs["peg"][0].stamp_s == pytest.approx(0.01 * k), 5.0)
        wall_s = time.monotonic()
        if not step_on_spring:
            assert node.steps_done == steps_before
            continue
        assert node.steps_done >= steps_before + steps_since_tick + 1
        assert node.steps_done * timestep_s >= sent_s - node.clock.wall_start_s  # level with the wall time sent at
        assert node.steps_done * timestep_s - (wall_s - node.clock.wall_start_s) <= timestep_s * (1 + 1e-5)
        answered_ns.append(int(round((node.time_origin_s + node.engine.time) * 1e9)))

    def each_answered() -> bool:  # each spring's steps published their state
        stamps_ns = [Time.from_msg(m.header.stamp).nanoseconds for m in states]
        return all(any(abs(stamp_ns - n) < 1000 for stamp_ns in stamps_ns) for n in answered_ns)
    assert ros_graph.spin_until(each_answered, 5.0)


def test_a_late_tick_publishes_a_state_every_publish_period_of_the_steps_it_catches_up(ros_graph):
    """A tick 0.1 s late (a starved machine) steps 100 steps and more, and publishes a state at least
    every 20 ms of them on the physics clock, not one at the end: the stiffness controller would take
    a few states a second for silence. (The last one may take up to two periods, so that a tick on
    time, with a step more or less than a period, still publishes once.)"""
    node = physics_node(ros_graph, scene="peg_in_hole")
    helper = ros_graph.create_node("helper")
    states = listen(ros_graph, helper, PartStateArray, PART_STATES)
    assert ros_graph.spin_until(lambda: len(states) >= 2, 10.0)
    ros_graph.executor.remove_node(node)  # no timer ticks but the one below
    # Judged by stamp from the physics time before the late tick: a state of an earlier tick may still
    # be on its way to the helper.
    before_s = node.time_origin_s + node.engine.time

    def stamps_after() -> np.ndarray:
        stamps_s = np.array([Time.from_msg(m.header.stamp).nanoseconds * 1e-9 for m in states])
        return stamps_s[stamps_s > before_s + 1e-9]
    node.clock.wall_start_s -= 0.1
    node.on_tick()
    assert ros_graph.spin_until(lambda: len(stamps_after()) >= 9, 10.0)
    gaps_s = np.diff(np.concatenate([[before_s], np.sort(stamps_after())]))
    assert np.all((gaps_s > 0.01 - 1e-6) & (gaps_s < 0.02 + 1e-6)), gaps_s


def hand_pose_message(stamp_s: float, x_m: float, frame_id: str = "world", w: float = 1.0):
    from geometry_msgs.msg import PoseStamped

    message = PoseStamped()
    message.header.stamp, message.header.frame_id = _stamp(stamp_s), frame_id
    message.pose.position.x, message.pose.position.z = x_m, 0.1
    message.pose.orientation.w = w
    return message


@pytest.mark.parametrize("follow_hand_pose", [True, False])
def test_a_hand_pose_moves_the_held_spring_and_publishes_its_state_at_once_on_the_wall_clock(ros_graph, follow_hand_pose):
    """The physics takes the hand poses itself: a pose newer than the held spring moves the spring's target by the
    hand's displacement and takes the steps due at once, before the controller's spring of it comes. A pose in
    another frame or not a rotation moves nothing (the controller rejects it). With follow_hand_pose false, or on
    simulated time, no pose is even heard."""
    from geometry_msgs.msg import PoseStamped
    from virdas_msgs.msg import HandSpring

    from virdas_ros.ros.subscriptions import message_waiting
    from virdas_ros.ros.topics import HAND_POSE, HAND_SPRING

    node = physics_node(ros_graph, scene="peg_in_hole", follow_hand_pose=follow_hand_pose)
    helper = ros_graph.create_node("helper")
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    poses = helper.create_publisher(PoseStamped, HAND_POSE, STREAM_QOS)
    states = listen(ros_graph, helper, PartStateArray, PART_STATES)
    assert ros_graph.spin_until(lambda: len(states) >= 2 and springs.get_subscription_count() > 0, 10.0)
    assert poses.get_subscription_count() == (1 if follow_hand_pose else 0)
    for timer in node.timers:  # from here on only the inputs' callbacks can step
        timer.cancel()
    com_m = node.engine.com2world("peg")[:3, 3].copy()
    poses.publish(hand_pose_message(5.0, 0.30))
    assert ros_graph.spin_until(lambda: not follow_hand_pose or node.hand.hand_poses, 5.0)
    springs.publish(hand_spring("peg", 5.0, com_m))  # the grasp: unstretched at pose 5.0
    assert ros_graph.spin_until(lambda: node.springs, 5.0)
    node.clock.wall_start_s = time.monotonic() - (node.steps_done + 3) * node.engine.timestep  # three steps due
    steps_before = node.steps_done
    poses.publish(hand_pose_message(5.01, 0.305, frame_id="map"))  # another frame
    poses.publish(hand_pose_message(5.01, 0.305, w=0.5))  # not a unit quaternion
    poses.publish(hand_pose_message(5.01, 0.305))  # 5 mm along x
    if not follow_hand_pose:
        assert not ros_graph.spin_until(lambda: node.steps_done > steps_before, 0.3)  # a deadline: nothing may step
        np.testing.assert_allclose(node.springs["peg"][0].target_position_m, com_m, rtol=0, atol=0)
        return
    assert ros_graph.spin_until(lambda: node.springs["peg"][0].stamp_s == pytest.approx(5.01), 5.0)
    moved = node.springs["peg"][0]
    np.testing.assert_allclose(moved.target_position_m, com_m + [0.005, 0.0, 0.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved.hand_linear_velocity_m_s, [0.5, 0.0, 0.0], rtol=1e-6)
    assert node.steps_done >= steps_before + 3  # stepped at once, no tick ran
    answered_ns = int(round((node.time_origin_s + node.engine.time) * 1e9))
    assert ros_graph.spin_until(lambda: any(abs(Time.from_msg(m.header.stamp).nanoseconds - answered_ns) < 1000
                                            for m in states), 5.0)
    # The controller's spring of that pose: held (its gains), no steps of its own.
    steps_after_pose = node.steps_done
    springs.publish(hand_spring("peg", 5.01, com_m + [0.005, 0.0, 0.0], stiffness=60.0))
    assert ros_graph.spin_until(lambda: node.springs["peg"][0].force_stiffness_n_per_m == 60.0, 5.0)
    assert node.steps_done == steps_after_pose
    # A pose waiting when a tick runs is taken before its first step, and the tick's state answers it.
    ros_graph.executor.remove_node(node)
    poses.publish(hand_pose_message(5.02, 0.31))
    pose_subscription = next(s for s in node.subscriptions if s.topic_name == node.resolve_topic_name(HAND_POSE))
    assert ros_graph.spin_until(lambda: message_waiting(pose_subscription, ros_graph.context), 5.0)
    node.clock.wall_start_s = time.monotonic() - (node.steps_done + 10) * node.engine.timestep
    node.on_tick()
    assert node.steps_done >= steps_after_pose + 10
    np.testing.assert_allclose(node.springs["peg"][0].target_position_m, com_m + [0.01, 0.0, 0.0], rtol=0, atol=1e-12)
    assert not node.hand_moved  # answered: the spring of that pose will bring no steps of its own


@pytest.mark.parametrize("tick_lead_s", [0.002, 0.0])
def test_after_answering_a_hand_pose_the_next_tick_comes_early_and_leaves_the_state_to_the_next_answer(
        ros_graph, tick_lead_s):
    """An answer to a hand pose brings the next tick forward to tick_lead_s before a publish period: that tick takes
    the steps due and publishes no state of its own (the next pose's answer is due shortly), and its timer goes back to
    the period. With tick_lead_s 0 the ticks keep their own phase."""
    from geometry_msgs.msg import PoseStamped
    from virdas_msgs.msg import HandSpring

    from virdas_ros.ros.topics import HAND_POSE, HAND_SPRING

    node = physics_node(ros_graph, scene="peg_in_hole", tick_lead_s=tick_lead_s)
    period_ns = 10_000_000  # publish_rate_hz 100
    helper = ros_graph.create_node("helper")
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    poses = helper.create_publisher(PoseStamped, HAND_POSE, STREAM_QOS)
    assert ros_graph.spin_until(lambda: springs.get_subscription_count() > 0 and poses.get_subscription_count() > 0
                                and node.steps_done > 0, 10.0)
    com_m = node.engine.com2world("peg")[:3, 3].copy()
    poses.publish(hand_pose_message(5.0, 0.30))
    assert ros_graph.spin_until(lambda: node.hand.hand_poses, 5.0)
    springs.publish(hand_spring("peg", 5.0, com_m))
    assert ros_graph.spin_until(lambda: node.springs, 5.0)
    # (the spring's own answer may have brought a tick forward already: let it pass)
    assert ros_graph.spin_until(lambda: not node.tick_phase.early, 5.0)
    # A pose that reaches the physics while a tick runs is answered by that tick, which brings nothing forward:
    # a pose at a time until one is answered by its own callback.
    for k in range(1, 21):
        poses.publish(hand_pose_message(5.0 + 0.01 * k, 0.30 + 0.001 * k))
        assert ros_graph.spin_until(lambda: node.hand.acted_pose_ns == 5_000_000_000 + 10_000_000 * k, 5.0)
        if node.tick_phase.early or not tick_lead_s:
            break
    else:
        raise AssertionError("no hand pose was answered by its own callback in 20 tries")
    answered_stamp, answered_steps = node.last_states_stamp, node.steps_done
    if not tick_lead_s:
        assert not node.tick_phase.early and node.tick_timer.timer_period_ns == period_ns
        return
    assert 0 < node.tick_timer.timer_period_ns <= period_ns - 2_000_000  # less the answer's own time
    assert ros_graph.spin_until(lambda: not node.tick_phase.early, 5.0)  # the early tick ran
    assert node.steps_done > answered_steps  # it stepped ...
    if node.steps_done - answered_steps <= 2 * node.steps_per_publish:
        assert node.last_states_stamp == answered_stamp  # ... and left the state to the next answer
    else:  # a stalled machine: a tick catching up publishes every whole period it steps (tick_chunks)
        assert node.last_states_stamp != answered_stamp
    assert node.tick_timer.timer_period_ns == period_ns
    # Without a next answer the tick after it publishes as every tick does.
    assert ros_graph.spin_until(lambda: node.last_states_stamp != answered_stamp, 5.0)


def test_on_simulated_time_the_physics_does_not_hear_the_hand_poses(ros_graph):
    from virdas_ros.ros.topics import HAND_POSE

    node = physics_node(ros_graph, scene="peg_in_hole", use_clock_lockstep=True)
    assert not node.hand.follow_hand_pose
    assert node.resolve_topic_name(HAND_POSE) not in {s.topic_name for s in node.subscriptions}


@pytest.mark.parametrize("mode", ["physical", "geometric"])
def test_once_a_spring_has_come_the_physics_stops_hearing_the_copies_it_ignores(ros_graph, mode):
    """The hand wrench is the viewers' copy once a spring has come, and so is the stiffness state outside geometric
    mode: the tick unsubscribes them (each would wake the physics once a hand pose), and the spring still drives."""
    from virdas_msgs.msg import HandSpring

    from virdas_ros.ros.topics import HAND_SPRING, HAND_WRENCH, STIFFNESS_STATE

    node = physics_node(ros_graph, scene="peg_in_hole", mode=mode)

    def topics() -> set[str]:
        return {subscription.topic_name for subscription in node.subscriptions}
    assert {HAND_WRENCH, STIFFNESS_STATE} <= topics()
    helper = ros_graph.create_node("helper")
    springs = helper.create_publisher(HandSpring, HAND_SPRING, STREAM_QOS)
    assert ros_graph.spin_until(lambda: springs.get_subscription_count() > 0, 10.0)
    springs.publish(hand_spring("peg", 0.0, node.engine.com2world("peg")[:3, 3] + [0.0, 0.0, 0.01]))
    assert ros_graph.spin_until(lambda: HAND_WRENCH not in topics(), 5.0)  # at the next tick
    assert (STIFFNESS_STATE in topics()) == (mode == "geometric")
    assert HAND_SPRING in topics() and node.springs
