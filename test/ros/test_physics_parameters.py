"""The physics node's parameters: what follows from them for the engine, the hand input and the outputs."""

from __future__ import annotations

import dataclasses

import pytest

from virdas_ros.ros.physics_parameters import PhysicsParameters

DEFAULTS = PhysicsParameters(
    scene="scene.yaml", rate_hz=1000.0, mode="physical", joint_design="chain", engine="bullet", use_clock_lockstep=False,
    replay_inputs="", publish_clock=False, publish_rate_hz=100.0, markers_rate_hz=10.0, contacts_rate_hz=100.0,
    wrench_timeout_s=0.2,
    spring_timeout_s=1.0, spring_extrapolate=True, geometric_stiffness_n_per_m=100.0, geometric_stiffness_nm_per_rad=1.0,
    geometric_time_constant_s=0.05, interference=True, interference_tolerance_m=1e-4, interference_episode_gap_s=0.1,
    max_steps_per_tick=100, checkpoint_file="", checkpoint_period_s=0.1, checkpoint_max_age_s=60.0, resume_wait_s=20.0,
    max_clock_jump_s=1.0, step_on_spring=True, follow_hand_pose=True, tick_lead_s=0.003)


def test_steps_per_publish_and_the_marker_period_follow_from_the_rates():
    assert DEFAULTS.timestep_s == pytest.approx(1e-3) and DEFAULTS.steps_per_publish == 10
    assert DEFAULTS.markers_period_s == pytest.approx(0.1)


def test_the_contacts_are_classified_at_every_publish_up_to_their_rate():
    assert DEFAULTS.publishes_per_contacts == 1  # states at 100 Hz, contacts up to 100 Hz
    assert dataclasses.replace(DEFAULTS, publish_rate_hz=1000.0).publishes_per_contacts == 10
    assert dataclasses.replace(DEFAULTS, publish_rate_hz=1000.0, contacts_rate_hz=0.0).publishes_per_contacts == 1
    assert dataclasses.replace(DEFAULTS, publish_rate_hz=50.0).publishes_per_contacts == 1
    assert dataclasses.replace(DEFAULTS, publish_rate_hz=300.0).steps_per_publish == 3  # 3.33 rounded
    assert dataclasses.replace(DEFAULTS, publish_rate_hz=5000.0).steps_per_publish == 1
    assert dataclasses.replace(DEFAULTS, publish_rate_hz=0.0).steps_per_publish == 1
    assert dataclasses.replace(DEFAULTS, markers_rate_hz=0.0).markers_period_s == pytest.approx(1e3)


def test_the_engine_options_name_an_engine_only_when_it_is_not_bullet_and_interference_only_in_geometric_mode():
    assert DEFAULTS.engine_options() == {"timestep_s": pytest.approx(1e-3), "mode": "physical", "joint_design": "chain"}
    geometric = dataclasses.replace(DEFAULTS, mode="geometric", interference=False).engine_options()
    assert geometric["interference"] is False and geometric["interference_tolerance_m"] == pytest.approx(1e-4)
    reference = dataclasses.replace(DEFAULTS, mode="geometric", engine="reference").engine_options()
    assert reference["engine"] == "reference" and "interference" not in reference


def test_the_hand_input_options_carry_the_timeouts_and_the_geometric_spring():
    assert DEFAULTS.hand_input_options() == {
        "wrench_timeout_s": 0.2, "spring_timeout_s": 1.0, "spring_extrapolate": True,
        "geometric_time_constant_s": 0.05, "geometric_stiffness": (100.0, 1.0), "follow_hand_pose": True}


def test_hand_poses_move_the_spring_only_on_the_wall_clock():
    assert not dataclasses.replace(DEFAULTS, use_clock_lockstep=True).hand_input_options()["follow_hand_pose"]
    assert not dataclasses.replace(DEFAULTS, use_clock_lockstep=True, replay_inputs="s.mcap"
                                   ).hand_input_options()["follow_hand_pose"]
    assert not dataclasses.replace(DEFAULTS, follow_hand_pose=False).hand_input_options()["follow_hand_pose"]


def test_a_re_simulation_needs_the_recorded_clock_and_starts_from_the_scene(ros_graph):
    from rclpy.parameter import Parameter

    from virdas_ros.core.errors import InputError
    from virdas_ros.ros.physics_parameters import declare_physics_parameters

    names = iter(range(100))

    def declared(**values):
        node = ros_graph.create_node(f"parameters_{next(names)}", parameter_overrides=[
            Parameter(name, value=value) for name, value in {"scene": "scene.yaml", **values}.items()])
        return declare_physics_parameters(node)

    assert declared(replay_inputs="session.mcap", use_clock_lockstep=True).replay_inputs == "session.mcap"
    with pytest.raises(InputError, match="replay_inputs needs use_clock_lockstep:=true"):
        declared(replay_inputs="session.mcap")
    with pytest.raises(InputError, match="checkpoint_file and replay_inputs exclude each other"):
        declared(replay_inputs="session.mcap", use_clock_lockstep=True, checkpoint_file="c.json")
    with pytest.raises(InputError, match="parameter scene must name a scene file"):
        declared(scene="")
    assert declared().tick_lead_s == pytest.approx(0.003)
    assert declared(tick_lead_s=0.0).tick_lead_s == 0.0
    with pytest.raises(InputError, match="parameter tick_lead_s must be >= 0, got -0.001"):
        declared(tick_lead_s=-0.001)
