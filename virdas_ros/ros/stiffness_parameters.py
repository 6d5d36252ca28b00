"""The stiffness controller node's parameters: names, defaults, descriptions and checks, read in one call."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from virdas_ros.core.errors import InputError
from virdas_ros.core.experience import default_table_path
from virdas_ros.core.stiffness import StiffnessConfig
from virdas_ros.physics.interface import MODES
from virdas_ros.ros.topics import SCENE_FRAME

DEFAULT_TIMESTEP_S = 0.001
"""The physics step when the scene names none [s]."""


@dataclass(frozen=True)
class StiffnessParameters:
    """The node's parameters after their checks (descriptions in :func:`declare_stiffness_parameters`)."""

    table_path: Path
    grasp_radius_m: float
    tracker_timeout_s: float
    max_stamp_jump_s: float
    timestep_s: float
    frame_id: str
    newest_pose_only: bool
    loop_delay_s: float
    measure_loop_delay: bool
    part_state_timeout_s: float
    slow_loop_warning_s: float
    gravity_compensation: bool
    damping_ratio: float
    mode: str
    spring_in_physics: bool

    def stiffness_config(self) -> StiffnessConfig:
        """The controller's configuration these parameters ask for (geometric mode: no dynamics)."""
        config = StiffnessConfig(timestep_s=self.timestep_s, loop_delay_s=self.loop_delay_s,
                                 damping_ratio=self.damping_ratio, spring_in_physics=self.spring_in_physics)
        return config.geometric_mode() if self.mode == "geometric" else config


def declare(node: Node, name: str, default, description: str):
    """Declare one parameter with its description and return its value."""
    return node.declare_parameter(name, default, ParameterDescriptor(description=description)).value


def declare_positive(node: Node, name: str, default: float, description: str) -> float:
    """A parameter that must be a finite number > 0."""
    value = float(declare(node, name, float(default), description))
    if not (math.isfinite(value) and value > 0.0):
        raise InputError(f"parameter {name} must be finite and > 0, got {value}")
    return value


def declare_scene_path(node: Node) -> str:
    """The required ``scene`` parameter."""
    scene_path = declare(node, "scene", "", "path of the scene YAML file (required)")
    if not scene_path:
        raise InputError("parameter scene is required: give the scene file, e.g. -p scene:=scenes/peg_in_hole.yaml")
    return scene_path


def declare_stiffness_parameters(node: Node, scene_timestep_s: float | None) -> StiffnessParameters:
    """Declare and check every parameter but ``scene``; InputError naming the first bad one."""
    p, positive = (lambda *a: declare(node, *a)), (lambda *a: declare_positive(node, *a))
    table_path = Path(p("experience_table", str(default_table_path()),
                        "path of the experience stiffness table (JSON); written on release and shutdown"))
    grasp_radius_m = positive("grasp_radius_m", 0.05, "on grasp onset, pick the movable part whose COM is nearest "
                              "the hand within this radius [m]")
    tracker_timeout_s = positive("tracker_timeout_s", 0.25, "release the part when no valid hand pose arrived for "
                                 "this long [s, node clock]")
    max_stamp_jump_s = positive(
        "max_stamp_jump_s", 1.0, "while a part is held, a hand pose stamped more than this ahead of the previous "
        "one, beyond the time that passed between them, is an outlier and rejected, as one that goes back is [s]; "
        "after tracker_timeout_s without a valid pose any stamp starts a new time base")
    timestep_s = positive("timestep_s", scene_timestep_s or DEFAULT_TIMESTEP_S,
                          "physics step the wrench acts over [s]; default the scene's timestep_s")
    frame_id = p("frame_id", SCENE_FRAME, "scene frame: hand poses must be in it, outputs are stamped with it")
    newest_pose_only = bool(p(
        "newest_pose_only", True, "take every hand pose waiting and act on the newest (one wrench); false: one "
        "update and wrench per pose, in order (a recording replayed on one executor with the physics)"))
    loop_delay_s = float(p("loop_delay_s", 0.02, "transport delay of the hand-part loop [s]: part-state age plus "
                           "message latency; the stability clamp keeps the coupling stable for it (0: the loop runs "
                           "in step with the physics)"))
    if not (math.isfinite(loop_delay_s) and loop_delay_s >= 0.0):
        raise InputError(f"parameter loop_delay_s must be >= 0, got {loop_delay_s}")
    measure_loop_delay = bool(p("measure_loop_delay", True, "clamp for the measured loop delay (part-state age plus "
                                "interval) when it exceeds loop_delay_s"))
    part_state_timeout_s = positive(
        "part_state_timeout_s", 0.25, "part states older than this mean the physics is silent (killed, "
        "restarting, cut off) [s]: until they return, the stiffnesses and the loop-delay estimate are held "
        "(no tuning, no clamp for the outage) and the spring pulls toward the last state heard")
    slow_loop_warning_s = positive(
        "slow_loop_warning_s", 0.1, "warn when the measured loop delay exceeds this while the stability clamp "
        "softens the held part's spring [s]: the physics is starved of CPU or its states come too rarely")
    gravity_compensation = bool(p("gravity_compensation", True, "add the held part's weight to the wrench, as a "
                                  "hand that carries it would"))
    damping_ratio = float(p("damping_ratio", 0.7, "zeta of the coupling damping D = 2 zeta sqrt(C m); 0 for a pure spring"))
    mode = p("mode", "physical", "physical: the spring pulls the part (tuned, damped, clamped); "
             "geometric: F = Cf P0, Cf fixed, the physics moves the part by F / Cf = P0")
    if mode not in MODES:
        raise InputError(f"parameter mode must be physical or geometric, got {mode!r}")
    spring_in_physics = bool(p(
        "spring_in_physics", True, "publish the spring on /hand/spring for the physics to evaluate at every step "
        "(the clamp then covers the physics step only); false: the physics applies /hand/wrench as held, and "
        "the clamp also covers the loop delay"))
    if mode == "geometric":  # no dynamics: no weight to carry and no delay to clamp for
        gravity_compensation, measure_loop_delay = False, False
    return StiffnessParameters(table_path, grasp_radius_m, tracker_timeout_s, max_stamp_jump_s, timestep_s, frame_id,
                               newest_pose_only, loop_delay_s, measure_loop_delay, part_state_timeout_s,
                               slow_loop_warning_s, gravity_compensation, damping_ratio, mode, spring_in_physics)
