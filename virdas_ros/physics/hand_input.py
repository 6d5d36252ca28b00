"""The hand's input to the engine at every step: the held wrenches or the held spring, their timeouts,
and geometric mode's goal poses (no rclpy; docs/stiffness.md, the loop).

The stiffness controller sends two inputs, of which the spring wins:

- a hand wrench (/hand/wrench, at the part's COM in the scene frame), held as it is until ``wrench_timeout_s``
  after it arrived;
- a hand spring (/hand/spring), evaluated on the part's state at every step (``core/coupling.py``)
  and held until ``spring_timeout_s`` after it arrived (a silent controller lets go). One part is
  held at a time. Once a spring has come, a wrench is the viewers' copy of its wrench, not an input.

With ``follow_hand_pose`` the physics also takes the hand poses (/hand/pose) itself and moves the held
spring on to each one newer than the spring (``core/coupling.retargeted``): a pose moves the part without
waiting for the controller's spring of it, which comes one hop and one process wake-up later. The spring's gains
stay the controller's; a pose moves only a spring whose own pose was heard here, and never keeps a silent controller's
spring alive.

In geometric mode neither pushes: the part is moved toward the pose they ask for
(``core/geometric_goal.py``), and that pose is the hand's target an interference event measures.
Times are the engine's [s] unless named scene times (engine time plus the scene time of engine time 0).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterable

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.coupling import HandSpring, retargeted, spring_target, spring_wrench_compiled
from virdas_ros.core.stiffness import follower_kernel
from virdas_ros.core.geometric_goal import approach_fraction, step_toward, wrench_goal
from virdas_ros.physics.interface import PhysicsEngine


def spring_elapsed_s(scene_now_s: float, stamp_s: float, age_s: float, timeout_s: float) -> float:
    """Time [s] since the hand pose a spring was computed for: by its stamp when that is on this clock
    (0 to ``timeout_s`` ago; it then covers the transport delay too), else its ``age_s`` since it arrived."""
    elapsed_s = scene_now_s - stamp_s
    return elapsed_s if 0.0 <= elapsed_s <= timeout_s else age_s


def usable_stiffness(force_n_per_m: float, torque_nm_per_rad: float) -> bool:
    """A controller's spring stiffnesses geometric mode can divide a wrench by: both finite and > 0."""
    return (math.isfinite(force_n_per_m) and force_n_per_m > 0
            and math.isfinite(torque_nm_per_rad) and torque_nm_per_rad > 0)


HAND_POSES_KEPT = 256
"""Hand poses remembered by stamp, to find the one a spring was computed for (2.56 s of poses at 100 Hz, a quarter
second at 1 kHz: a spring later than that is held as it came)."""

HandPose = tuple[int, np.ndarray, np.ndarray]  # stamp [ns], position (3,) [m], unit quaternion (4,) xyzw, scene frame


class HandInput:
    """What the hand holds on the engine's parts, applied by :meth:`apply` before every step.

    ``wrenches``: part -> (force [N], torque [N m] at the COM, scene frame, engine time received [s]);
    ``springs``: part -> (spring, engine time received [s]); ``spring_seen``: a spring has come
    (wrenches are then ignored); ``targets``: part -> (position [m], Rotation) the hand asks the held
    part to be at (geometric mode). ``geometric_stiffness`` (Cf [N/m], Cs [N m/rad]) turns a wrench back
    into the displacement the controller's spring asked for; ``geometric_time_constant_s`` is the lag
    of the approach to it. ``follow_hand_pose``: :meth:`take_hand_pose` moves the held spring on to newer poses.
    """

    def __init__(self, engine: PhysicsEngine, *, wrench_timeout_s: float, spring_timeout_s: float,
                 spring_extrapolate: bool, geometric_stiffness: tuple[float, float],
                 geometric_time_constant_s: float, follow_hand_pose: bool = False) -> None:
        self.engine = engine
        self.wrench_timeout_s = wrench_timeout_s
        self.spring_timeout_s = spring_timeout_s
        self.spring_extrapolate = spring_extrapolate
        self.geometric_stiffness = geometric_stiffness
        self.geometric_time_constant_s = geometric_time_constant_s
        self.wrenches: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
        self.springs: dict[str, tuple[HandSpring, float]] = {}
        self.spring_seen = False
        self.goals: dict[str, tuple[np.ndarray, Rotation]] = {}
        self.grasp_poses: dict[str, np.ndarray] = {}  # part -> its (4, 4) COM pose when the wrenches began
        self.targets: dict[str, tuple[np.ndarray, Rotation]] = {}
        self.follow_hand_pose = follow_hand_pose
        self.hand_poses: OrderedDict[int, HandPose] = OrderedDict()  # stamp [ns] -> pose, oldest first
        # The controller's newest spring (as it came) and the stamp [ns] of its hand pose; and the stamp [ns] of the
        # newest hand pose the held spring has been moved to (None: none yet for this spring's grasp).
        self.spring_base: tuple[HandSpring, int] | None = None
        self.acted_pose_ns: int | None = None
        follower_kernel.warm_up()  # once per process: no step waits for numba

    def holds(self, part: str) -> bool:
        return part in self.wrenches or part in self.springs

    # --- inputs ------------------------------------------------------------------------------
    def take_wrench(self, part: str, force_n: np.ndarray, torque_nm: np.ndarray) -> None:
        """Hold a (checked) hand wrench on ``part`` from now on; in geometric mode also its goal pose,
        measured from the part's pose at the first wrench of the grasp."""
        engine = self.engine
        self.wrenches[part] = (force_n, torque_nm, engine.time)
        if engine.mode == "geometric":
            if part not in self.grasp_poses:
                self.grasp_poses = {part: engine.com2world(part).copy()}
            self.goals[part] = wrench_goal(self.grasp_poses[part], force_n, torque_nm, *self.geometric_stiffness)

    def release_wrenches(self) -> None:
        """The controller holds nothing: no wrench, no goal, and the next wrench starts a new grasp."""
        self.wrenches.clear()
        self.goals.clear()
        self.grasp_poses = {}

    def take_spring(self, spring: HandSpring, stamp_ns: int | None = None) -> bool:
        """Hold ``spring`` (on ``spring.part_name``, alone) from now on; ``stamp_ns``: its exact stamp [ns] (else
        its ``stamp_s`` rounded). Moved on to the newest hand pose heard, if that is newer and its own pose was
        heard. True when it brings the hand to a pose the held spring had not been moved to yet."""
        stamp_ns = round(spring.stamp_s * 1e9) if stamp_ns is None else stamp_ns
        base = self.spring_base
        if base is None or base[0].part_name != spring.part_name:
            self.acted_pose_ns = None  # a new grasp
        self.spring_base = (spring, stamp_ns)
        held, reached_ns = self._moved_on(spring, stamp_ns)
        self.springs = {spring.part_name: (held, self.engine.time)}
        if self.acted_pose_ns is not None and reached_ns <= self.acted_pose_ns:
            return False
        self.acted_pose_ns = reached_ns
        return True

    def take_hand_pose(self, stamp_ns: int, position_m: np.ndarray, quat_xyzw: np.ndarray) -> bool:
        """Remember a checked hand pose (scene frame) and move the held spring on to it when it is newer than every
        pose the spring has been moved to; True when it moved. A stamp older than the newest remembered starts
        the memory afresh (a tracker on a new time base); the same stamp again is ignored."""
        poses = self.hand_poses
        if poses:
            newest_ns = next(reversed(poses))
            if stamp_ns == newest_ns:
                return False
            if stamp_ns < newest_ns:
                poses.clear()
        poses[stamp_ns] = (stamp_ns, position_m, quat_xyzw)
        if len(poses) > HAND_POSES_KEPT:
            poses.popitem(last=False)
        base = self.spring_base
        if base is None or base[0].part_name not in self.springs:
            return False
        spring, base_ns = base
        if self.acted_pose_ns is not None and stamp_ns <= self.acted_pose_ns:
            return False
        moved, reached_ns = self._moved_on(spring, base_ns)
        if reached_ns != stamp_ns:
            return False
        _, received_s = self.springs[spring.part_name]
        self.springs = {spring.part_name: (moved, received_s)}  # the controller's silence is still timed from its spring
        self.acted_pose_ns = stamp_ns
        return True

    def _moved_on(self, spring: HandSpring, stamp_ns: int) -> tuple[HandSpring, int]:
        """``spring`` (stamped ``stamp_ns``) moved on to the newest remembered hand pose, and that pose's stamp [ns];
        as it is, with its own stamp, without a newer pose, without its own pose remembered, or with a newer one
        further than ``spring_timeout_s`` from it (a jump the controller answers by letting go)."""
        poses = self.hand_poses
        if not self.follow_hand_pose or not poses:
            return spring, stamp_ns
        newest_ns = next(reversed(poses))
        then = poses.get(stamp_ns)
        if then is None or not 0 < newest_ns - stamp_ns <= self.spring_timeout_s * 1e9:
            return spring, stamp_ns
        return retargeted(spring, then, poses[newest_ns]), newest_ns

    def release_all(self) -> None:
        self.springs.clear()
        self.wrenches.clear()
        self.spring_base, self.acted_pose_ns = None, None

    def drop(self, parts: Iterable[str]) -> None:
        """Let go of ``parts`` (rolled back: the input that made them diverge must not go on)."""
        for part in parts:
            self.wrenches.pop(part, None)
            self.springs.pop(part, None)
        if self.spring_base is not None and self.spring_base[0].part_name not in self.springs:
            self.spring_base, self.acted_pose_ns = None, None

    def use_spring_stiffness(self, force_n_per_m: float, torque_nm_per_rad: float) -> None:
        """The controller's spring stiffnesses, when usable, for geometric mode's wrench goals."""
        if usable_stiffness(force_n_per_m, torque_nm_per_rad):
            self.geometric_stiffness = (force_n_per_m, torque_nm_per_rad)

    def drag_lines_m(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The hand's pull on each held part, as lines (start [m], end [m]) for a viewer: from the COM by the
        wrench's displacement ``F / Cf``, or from the COM to the spring's target."""
        com2world = self.engine.com2world
        lines = []
        for part, (force_n, _, _) in self.wrenches.items():
            com_m = com2world(part)[:3, 3]
            lines.append((com_m, com_m + force_n / self.geometric_stiffness[0]))
        for part, (spring, _) in self.springs.items():
            lines.append((com2world(part)[:3, 3], spring.target_position_m))
        return lines

    # --- every step --------------------------------------------------------------------------
    def apply(self, time_origin_s: float) -> list[str]:
        """Apply the held input for the next step (``time_origin_s``: the scene time of engine time 0);
        returns the parts whose spring timed out and was let go."""
        if self.spring_seen:
            return self._apply_springs(time_origin_s)
        self._apply_wrenches()
        return []

    def _apply_springs(self, time_origin_s: float) -> list[str]:
        engine = self.engine
        now_s = engine.time
        expired = []
        for part, (spring, received_s) in list(self.springs.items()):
            age_s = now_s - received_s
            if age_s > self.spring_timeout_s:
                del self.springs[part]
                expired.append(part)
                continue
            elapsed_s = spring_elapsed_s(time_origin_s + now_s, spring.stamp_s, age_s, self.spring_timeout_s)
            if engine.mode == "geometric":
                target_m, target_rotation = spring_target(spring, elapsed_s, self.spring_extrapolate)
                self.targets = {part: (target_m, target_rotation)}
                self._step_toward(part, target_m, target_rotation)
                continue
            position_m, quaternion_xyzw, linear_m_s, angular_rad_s = engine.com_state(part)
            force_n, torque_nm = spring_wrench_compiled(spring, elapsed_s, position_m, quaternion_xyzw,
                                                        linear_m_s, angular_rad_s, self.spring_extrapolate)
            engine.apply_wrench(part, force_n, torque_nm)
        return expired

    def _apply_wrenches(self) -> None:
        engine = self.engine
        now_s = engine.time
        for part, (force_n, torque_nm, received_s) in list(self.wrenches.items()):
            if now_s - received_s > self.wrench_timeout_s:
                del self.wrenches[part]
                continue
            if engine.mode == "geometric":
                goal = self.goals.get(part)
                if goal is None:
                    continue
                self.targets = {part: goal}
                self._step_toward(part, *goal)
            else:
                engine.apply_wrench(part, force_n, torque_nm)

    def _step_toward(self, part: str, goal_m: np.ndarray, goal_rotation: Rotation) -> None:
        engine = self.engine
        fraction = approach_fraction(engine.timestep, self.geometric_time_constant_s)
        engine.command_displacement(part, *step_toward(engine.com2world(part), goal_m, goal_rotation, fraction))
