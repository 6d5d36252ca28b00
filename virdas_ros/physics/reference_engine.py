"""The reference engine: the PhysicsEngine interface over the pure-numpy RK4 integrator, for scenes without contacts.

Bodies are the scene's dynamic parts; a body's frame is its *COM frame* (the part's axes, origin
at the centre of mass), with the part's full inertia tensor in those axes. Fixed parts do not
move and are the world to the joints. No contacts are modelled: a scene that needs them (a
ground plane under a dynamic part, or two collidable parts, one of them dynamic, that no joint
joins) raises PhysicsError unless ``contacts="ignore"`` (benchmarks of joint accuracy).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import PhysicsError
from virdas_ros.core.joint_motion import (
    ROTATION_ROW_COUNT, WORLD, JointDef, anchor_frame_world, equality_rows, joint_coordinates, project_twist, shift_rows,
)
from virdas_ros.core.reference_integrator import (
    STABILIZATIONS, JointConstraint, ReferenceIntegrator, RigidBody, RigidState, rotate_quaternions,
)
from virdas_ros.physics.interface import (
    DEFAULT_TIMESTEP_S, ContactSet, EngineBase, EngineState, GuardLimits, JointChanges, PartOutputs, PartState, StepResult,
    checked_vector, outputs_from_part_states, same_joint_geometry,
)
from virdas_ros.physics.scene_loader import LoadedScene

CONTACT_POLICIES = ("error", "ignore")


def contact_needs(scene: LoadedScene) -> list[str]:
    """Why ``scene`` needs contact modelling (empty: it does not): the ground under dynamic parts,
    and collidable pairs (one part dynamic) that none of the scene's joints join."""
    dynamic = {p.name for p in scene.parts if not p.spec.fixed and p.mass_kg > 0}
    collidable = [p.name for p in scene.parts if p.spec.collision.shape != "none"]
    reasons = []
    if scene.spec.ground.enabled and any(name in dynamic for name in collidable):
        reasons.append("the ground plane under dynamic parts")
    jointed = {frozenset((j.parent, j.child)) for j in scene.spec.joints}
    loose = [(a, b) for i, a in enumerate(collidable) for b in collidable[i + 1:]
             if (a in dynamic or b in dynamic) and frozenset((a, b)) not in jointed]
    if loose:
        shown = ", ".join(f"{a}-{b}" for a, b in loose[:4]) + (f" and {len(loose) - 4} more" if len(loose) > 4 else "")
        reasons.append(f"collidable pairs without a joint ({shown})")
    return reasons


class ReferenceEngine(EngineBase):
    """The reference integrator behind the engine interface (virdas_ros.physics.interface.PhysicsEngine).

    Args:
        scene: the loaded scene.
        timestep_s: the step [s]; default the scene's, else 1 ms.
        mode: "physical" or "geometric".
        contacts: "error" (a scene that needs contacts raises PhysicsError) or "ignore".
        stabilization, baumgarte_fraction: passed to the ReferenceIntegrator.
        joint_design: accepted for a drop-in replacement of BulletEngine and ignored.
    """

    def __init__(self, scene: LoadedScene, *, timestep_s: float | None = None, mode: str = "physical",
                 contacts: str = "error", guard: GuardLimits = GuardLimits(), stabilization: str = "both",
                 baumgarte_fraction: float = 0.1, joint_design: str | None = None):
        if contacts not in CONTACT_POLICIES:
            raise PhysicsError(f"contacts {contacts!r}: expected one of {', '.join(CONTACT_POLICIES)}")
        if stabilization not in STABILIZATIONS:
            raise PhysicsError(f"stabilization {stabilization!r}: expected one of {', '.join(STABILIZATIONS)}")
        needs = contact_needs(scene)
        if needs and contacts == "error":
            raise PhysicsError(f"scene {scene.spec.name!r} needs contacts ({'; '.join(needs)}); the reference engine "
                               "models none: use engine 'bullet', or contacts='ignore' to simulate without them")
        timestep = timestep_s if timestep_s is not None else (scene.spec.timestep_s or DEFAULT_TIMESTEP_S)
        if not (isinstance(timestep, (int, float)) and math.isfinite(timestep) and 0 < timestep <= 0.1):
            raise PhysicsError(f"timestep_s {timestep!r}: expected a number in (0, 0.1]")
        self.scene = scene
        self.guard = guard
        self._timestep = float(timestep)
        self._time = 0.0
        self._mode = "physical"
        self._names = tuple(part.name for part in scene.parts)
        self._index = {name: i for i, name in enumerate(self._names)}
        self._fixed = {p.name for p in scene.parts if p.spec.fixed or p.mass_kg <= 0}
        self._body_of: dict[str, int] = {}
        bodies: list[RigidBody] = []
        positions: list[np.ndarray] = []
        quaternions: list[np.ndarray] = []
        self._com2world_fixed: dict[str, np.ndarray] = {}
        self._com_part: dict[str, np.ndarray] = {}
        for part in scene.parts:
            com2part = np.eye(4)
            com2part[:3, 3] = part.com_part_m
            com2world = part.spec.part2world @ com2part
            self._com_part[part.name] = part.com_part_m
            if part.name in self._fixed:
                self._com2world_fixed[part.name] = com2world
                continue
            self._body_of[part.name] = len(bodies)
            inertia = 0.5 * (part.inertia_kg_m2 + part.inertia_kg_m2.T)
            bodies.append(RigidBody(part.name, part.mass_kg, inertia))
            positions.append(com2world[:3, 3])
            quaternions.append(Rotation.from_matrix(com2world[:3, :3]).as_quat())
        if not bodies:
            raise PhysicsError(f"scene {scene.spec.name!r}: no dynamic part for the reference engine to move")
        self._state = RigidState.make(np.array(positions), np.array(quaternions))
        self._last_good = self._state.copy()
        self.integrator = ReferenceIntegrator(bodies, gravity_m_s2=scene.spec.gravity_m_s2, stabilization=stabilization,
                                              baumgarte_fraction=baumgarte_fraction)
        self._joints: dict[str, tuple[JointDef, JointConstraint]] = {}
        self._wrenches: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._displacements: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.mode = mode
        if scene.spec.joints:
            self.set_joints(scene.spec.joints)

    # --- the small interface -------------------------------------------------------------
    def _enter_mode(self, value: str) -> None:
        if value == "geometric":
            self._state.linear_m_s[:] = 0.0
            self._state.angular_rad_s[:] = 0.0

    def _is_fixed(self, part: str) -> bool:
        return part in self._fixed

    @property
    def joints(self) -> dict[str, JointDef]:
        return {name: joint for name, (joint, _) in self._joints.items()}

    def close(self) -> None:
        """Nothing to release (the interface's symmetry with BulletEngine)."""

    # --- poses ---------------------------------------------------------------------------
    def com2world(self, part: str) -> np.ndarray:
        """The part's COM frame (part axes, origin at the COM) in the scene frame, (4, 4)."""
        self.index_of(part)
        if part in self._fixed:
            return self._com2world_fixed[part].copy()
        return self._state.pose(self._body_of[part])

    def part2world(self, part: str) -> np.ndarray:
        """The part (mesh) frame in the scene frame, (4, 4)."""
        pose = self.com2world(part)
        pose[:3, 3] = pose[:3, 3] - pose[:3, :3] @ self._com_part[part]
        return pose

    def _frame_of(self, part: str) -> tuple[int | None, np.ndarray]:
        """(body index or None, the frame the joint anchors attach to in the scene frame (4, 4)):
        a fixed part is the world to the integrator, its anchors live in the scene frame."""
        if part == WORLD or part in self._fixed:
            return None, np.eye(4)
        body = self._body_of[part]
        return body, self._state.pose(body)

    def part_states(self) -> list[PartState]:
        constrained = {p for joint, _ in self._joints.values() for p in (joint.parent, joint.child)}
        result = []
        for name in self._names:
            pose = self.com2world(name)
            body = self._body_of.get(name)
            linear = np.zeros(3) if body is None else self._state.linear_m_s[body].copy()
            angular = np.zeros(3) if body is None else self._state.angular_rad_s[body].copy()
            fixed = name in self._fixed
            result.append(PartState(name, pose[:3, 3], Rotation.from_matrix(pose[:3, :3]).as_quat(), linear, angular,
                                    fixed, fixed or name in constrained))
        return result

    def part_outputs(self) -> PartOutputs:
        return outputs_from_part_states(self)

    def com_state(self, part: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One part's COM position, orientation (xyzw), linear and angular velocity (see BulletEngine.com_state)."""
        state = next(s for s in self.part_states() if s.name == part)
        return state.position_m, state.quaternion_xyzw, state.linear_m_s, state.angular_rad_s

    def get_state(self) -> EngineState:
        states = self.part_states()
        return EngineState(self._time, self._names, np.array([s.position_m for s in states]),
                           np.array([s.quaternion_xyzw for s in states]), np.array([s.linear_m_s for s in states]),
                           np.array([s.angular_rad_s for s in states]))

    def set_state(self, state: EngineState) -> None:
        """Restore a snapshot from ``get_state`` (same parts); joints keep their anchors."""
        if tuple(state.names) != self._names:
            raise PhysicsError(f"set_state: the snapshot's parts {list(state.names)} differ from the scene's {list(self._names)}")
        arrays = (state.positions_m, state.quaternions_xyzw, state.linear_m_s, state.angular_rad_s)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise PhysicsError("set_state: the snapshot holds non-finite values")
        for name, body in self._body_of.items():
            i = self._index[name]
            self._state.positions_m[body] = state.positions_m[i]
            self._state.quaternions_xyzw[body] = state.quaternions_xyzw[i] / np.linalg.norm(state.quaternions_xyzw[i])
            self._state.linear_m_s[body] = state.linear_m_s[i]
            self._state.angular_rad_s[body] = state.angular_rad_s[i]
        self._time = float(state.time_s)
        self._last_good = self._state.copy()

    # --- inputs ----------------------------------------------------------------------------
    def apply_wrench(self, part: str, force_world_n, torque_world_nm) -> None:
        """Add a force [N] and torque [N m] (scene frame) at the part's COM for the next step."""
        self.index_of(part, "apply_wrench")
        force = checked_vector(force_world_n, "apply_wrench", part, "force")
        torque = checked_vector(torque_world_nm, "apply_wrench", part, "torque")
        body = self._body_of.get(part)
        if body is None:
            return  # a fixed part does not move
        previous = self._wrenches.get(body, (np.zeros(3), np.zeros(3)))
        self._wrenches[body] = (previous[0] + force, previous[1] + torque)

    def apply_wrench_com(self, part: str, force_com_n, torque_com_nm) -> None:
        """``apply_wrench`` with force and torque in the part's COM frame."""
        rotation = self.com2world(part)[:3, :3] if part in self._index else np.eye(3)
        self.apply_wrench(part, rotation @ checked_vector(force_com_n, "apply_wrench", part, "force"),
                          rotation @ checked_vector(torque_com_nm, "apply_wrench", part, "torque"))

    def command_displacement(self, part: str, translation_world_m, rotation_world_rad) -> None:
        """Geometric mode: move the part by this much (scene frame, about its COM) at the next step,
        within its joints' free motion."""
        self.index_of(part, "command_displacement")
        translation = checked_vector(translation_world_m, "command_displacement", part, "translation")
        rotation = checked_vector(rotation_world_rad, "command_displacement", part, "rotation")
        body = self._body_of.get(part)
        if body is None:
            return
        previous = self._displacements.get(body, (np.zeros(3), np.zeros(3)))
        self._displacements[body] = (previous[0] + translation, previous[1] + rotation)

    # --- joints ------------------------------------------------------------------------------
    def validate_joint(self, joint: JointDef) -> None:
        """Raise PhysicsError if the joint names an unknown part, joins two fixed parts, or has a fixed child."""
        super().validate_joint(joint)
        if joint.child in self._fixed:
            raise PhysicsError(f"joint {joint.name!r}: the child {joint.child!r} is fixed; the reference engine needs the "
                               "moving part as the child")

    def _constraint(self, joint: JointDef) -> JointConstraint:
        child_part, parent_part = joint.child, joint.parent
        child, child2world = self._frame_of(child_part)
        if child is None:  # validate_joint refuses a fixed child
            raise PhysicsError(f"joint {joint.name!r}: the child {child_part!r} is fixed")
        parent, parent2world = self._frame_of(parent_part)
        anchor2world = anchor_frame_world(joint, self.com2world(child_part)[:3, 3])
        return JointConstraint(joint.type, parent, child, np.linalg.inv(parent2world) @ anchor2world,
                               np.linalg.inv(child2world) @ anchor2world, joint.translation_range_m,
                               joint.rotation_range_rad, joint.name)

    def set_joints(self, joints: Iterable[JointDef]) -> JointChanges:
        """Make the engine's joints exactly ``joints`` (validated first: a bad joint changes nothing)."""
        joints = self._validated_joints(joints)
        wanted = {joint.name: joint for joint in joints}
        removed = tuple(name for name in self._joints if name not in wanted)
        added: list[str] = []
        changed: list[str] = []
        new: dict[str, tuple[JointDef, JointConstraint]] = {}
        for joint in joints:
            old = self._joints.get(joint.name)
            if old is not None and same_joint_geometry(old[0], joint):
                constraint = old[1]
                old_ranges = (old[0].translation_range_m, old[0].rotation_range_rad)
                if old_ranges != (joint.translation_range_m, joint.rotation_range_rad):
                    constraint = JointConstraint(constraint.type, constraint.parent, constraint.child, constraint.anchor2parent,
                                                 constraint.anchor2child, joint.translation_range_m, joint.rotation_range_rad,
                                                 joint.name)
                    changed.append(joint.name)
                new[joint.name] = (joint, constraint)
                continue
            (changed if old is not None else added).append(joint.name)
            new[joint.name] = (joint, self._constraint(joint))
        self._joints = new
        self.integrator.joints = [constraint for _, constraint in new.values()]
        return JointChanges(tuple(added), tuple(changed), removed)

    def add_joint(self, joint: JointDef) -> None:
        """Form a joint at the parts' current poses."""
        if joint.name in self._joints:
            raise PhysicsError(f"joint {joint.name!r} exists already")
        self.set_joints([j for j, _ in self._joints.values()] + [joint])

    def remove_joint(self, name: str) -> None:
        if name not in self._joints:
            raise PhysicsError(f"remove_joint: no joint named {name!r}")
        self.set_joints([j for n, (j, _) in self._joints.items() if n != name])

    def _anchor_poses(self, constraint: JointConstraint) -> tuple[np.ndarray, np.ndarray]:
        parent_pose = np.eye(4) if constraint.parent is None else self._state.pose(constraint.parent)
        return parent_pose @ constraint.anchor2parent, self._state.pose(constraint.child) @ constraint.anchor2child

    def joint_errors(self) -> dict[str, tuple[float, float]]:
        """Current violation of every joint: (translation [m], rotation [rad]), measured as BulletEngine does."""
        result = {}
        for name, (joint, constraint) in self._joints.items():
            errors, _ = equality_rows(joint.type, *self._anchor_poses(constraint))
            n_rotation = ROTATION_ROW_COUNT[joint.type]
            result[name] = (float(np.max(np.abs(errors[n_rotation:]), initial=0.0)),
                            float(np.max(np.abs(errors[:n_rotation]), initial=0.0)))
        return result

    def joint_coordinates(self, name: str) -> dict[str, float]:
        if name not in self._joints:
            raise PhysicsError(f"joint_coordinates: no joint named {name!r}")
        joint, constraint = self._joints[name]
        return joint_coordinates(joint.type, *self._anchor_poses(constraint))

    def contacts(self, refresh: bool = False) -> ContactSet:
        """No contacts are modelled: always empty."""
        return ContactSet((), frozenset(), frozenset())

    # --- stepping ----------------------------------------------------------------------------
    def step(self, steps: int = 1) -> StepResult:
        """Advance ``steps`` timesteps; a diverging step is rolled back and ends the call early."""
        n = len(self.integrator.bodies)
        for done in range(1, self._checked_steps(steps) + 1):
            if self._mode == "geometric":
                self._step_geometric()
            else:
                forces, torques = np.zeros((n, 3)), np.zeros((n, 3))
                for body, (force, torque) in self._wrenches.items():
                    forces[body], torques[body] = force, torque
                self._wrenches.clear()
                self._displacements.clear()
                self._state = self.integrator.step(self._state, self._timestep, time_s=self._time, forces_n=forces,
                                                   torques_nm=torques)
            bad = self._check_guard()
            if bad is not None:
                message, parts = bad
                self._state = self._last_good.copy()
                self._wrenches.clear()
                self._displacements.clear()
                return StepResult(False, self._time, done, True, message, parts)
            self._time += self._timestep
            self._last_good = self._state.copy()
        stats = self.integrator.stats
        return StepResult(True, self._time, steps, joint_error_m=stats.error_m, joint_error_rad=stats.error_rad)

    def _step_geometric(self) -> None:
        self._wrenches.clear()
        state = self._state
        for body, (translation, rotation) in self._displacements.items():
            com = state.positions_m[body]
            rows = []
            for joint, constraint in self._joints.values():
                if body not in (constraint.parent, constraint.child):
                    continue
                parent_anchor, child_anchor = self._anchor_poses(constraint)
                _, joint_rows = equality_rows(joint.type, parent_anchor, child_anchor)
                if joint_rows.size:
                    rows.append(shift_rows(joint_rows, child_anchor[:3, 3], com))
            stacked = np.vstack(rows) if rows else np.zeros((0, 6))
            size = float(np.linalg.norm(self.scene.part(self.integrator.bodies[body].name).mesh.extents))
            twist = project_twist(np.concatenate([rotation, translation]), stacked, max(size, 1e-3))
            state.quaternions_xyzw[body] = rotate_quaternions(state.quaternions_xyzw[body:body + 1], twist[None, :3])[0]
            state.positions_m[body] = com + twist[3:]
        self._displacements.clear()
        state.linear_m_s[:] = 0.0
        state.angular_rad_s[:] = 0.0
        if self._joints:
            self.integrator.project(state, self._timestep)
            state.linear_m_s[:] = 0.0
            state.angular_rad_s[:] = 0.0

    def _check_guard(self) -> tuple[str, tuple[str, ...]] | None:
        s = self._state
        names = [body.name for body in self.integrator.bodies]
        finite = (np.isfinite(s.positions_m).all(axis=1) & np.isfinite(s.quaternions_xyzw).all(axis=1)
                  & np.isfinite(s.linear_m_s).all(axis=1) & np.isfinite(s.angular_rad_s).all(axis=1))
        if not finite.all():
            bad = tuple(names[k] for k in np.flatnonzero(~finite))
            return f"non-finite state of {', '.join(bad)} at t = {self._time:.6f} s", bad
        speed = np.linalg.norm(s.linear_m_s, axis=1)
        spin = np.linalg.norm(s.angular_rad_s, axis=1)
        distance = np.linalg.norm(s.positions_m, axis=1)
        exploding = ((speed > self.guard.max_speed_m_s) | (spin > self.guard.max_spin_rad_s)
                     | (distance > self.guard.max_distance_m))
        if exploding.any():
            k = int(np.flatnonzero(exploding)[0])
            bad = tuple(names[j] for j in np.flatnonzero(exploding))
            return (f"exploding state of {', '.join(bad)} at t = {self._time:.6f} s "
                    f"(speed {speed[k]:.3g} m/s, spin {spin[k]:.3g} rad/s, distance {distance[k]:.3g} m)"), bad
        return None


__all__ = ("CONTACT_POLICIES", "ReferenceEngine", "contact_needs")
