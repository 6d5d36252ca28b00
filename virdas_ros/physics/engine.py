"""The PyBullet implementation of the physics engine interface (joints, contacts, guard, modes).

The interface, its data types and its frames are in ``virdas_ros.physics.interface``; this module
realizes them with PyBullet (DIRECT) and the joint designs of ``virdas_ros.physics.projection`` and
``virdas_ros.physics.chain_design``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
import dataclasses

import numpy as np
import pybullet
from scipy.spatial.transform import Rotation

from virdas_ros.core.contacts import ContactTracker, MeshFeatures, classify_contact, combine_friction
from virdas_ros.core.errors import PhysicsError
from virdas_ros.core.interference import (
    DEFAULT_BISECTIONS, DEFAULT_TOLERANCE_M, allowed_depths, interpolate_pose, largest_free_fraction, motion_between,
    secant_fraction, slide_translation, within,
)
from virdas_ros.core.pair_surfaces import applied_friction, friction_target, solve_values
from virdas_ros.core.reach import Reach, can_touch
from virdas_ros.core.scene import SleepSpec
from virdas_ros.core.joint_motion import (
    WORLD, JointDef, anchor_frame_world, equality_rows, joint_coordinates, project_twist, rotation_matrix, shift_rows,
)
from virdas_ros.physics import bullet_direct
from virdas_ros.physics.bodies import INFINITE_FRICTION, Body, create_body
from virdas_ros.physics.chain_design import ChainBuilder
from virdas_ros.physics.joints import (
    DEFAULT_JOINT_DESIGN, JOINT_DESIGNS, BodyStates, JointRecord, ProjectionReport, joint_anchor_poses, joint_errors,
)
from virdas_ros.physics.projection import ProjectionSolver
from virdas_ros.physics.interface import (
    DEFAULT_TIMESTEP_S, ContactRecord, ContactSet, EngineBase, EngineState, GuardLimits, JointChanges, PartOutputs, PartState,
    StepResult, checked_vector, same_joint_geometry,
)
from virdas_ros.physics.scene_loader import LoadedScene
from virdas_ros.physics import state_kernel, step_kernel
from virdas_ros.physics.projection_kernel import NO_MOBILE, NO_ROWS, NOT_FINITE, PROJECTED
from virdas_ros.physics.state_kernel import (
    com_wrench_to_world, copy_states, frames, guard_ok, keep_if_good, matrices_to_quaternions, pack_rows, unpack_rows,
)

# Joints whose mated faces are the only ones the pair can bring together: the pair's contacts
# are switched off. Joints that slide along an axis (prismatic, cylindrical: T2) keep them,
# since the slide ends on faces the joint does not mate (a hole's bottom, a rail's end).
CONTACT_FREE_JOINTS = frozenset({"fixed", "revolute", "spherical", "planar", "cylinder_plane", "sphere_plane"})

# Largest correction (m, rad) from the current pose to the analysis' seated pose that a new
# joint makes; larger differences mean the analysis and the engine disagree, so keep the pose.
SNAP_LIMITS = (2.0e-3, np.radians(2.0))

# After this many rollbacks in a row to the same state, the parts involved are reset to their
# initial poses at rest (the state they are rolled back to keeps failing).
RESPAWN_AFTER_ROLLBACKS = 3

# Bullet widens every body's broadphase box by its contact breaking threshold (0.02 m) and links
# the bodies whose widened boxes overlap into one island: the engine's islands are found the same way.
BROADPHASE_WIDENING_M = 0.02

# How often the engine looks for still islands to put to sleep [s].
SLEEP_CHECK_PERIOD_S = 0.02

# Two parts whose reaches (virdas_ros.core.reach) stay this far apart are never collision-checked [m].
REACH_MARGIN_M = 1e-3
# Joints whose moving part's reach is bounded when their parent does not move (world or a fixed part).
REACH_JOINTS = frozenset({"fixed", "prismatic", "revolute", "cylindrical", "spherical"})


# The report of a step without a projection (no joints, or the chain design); never modified.
_NOT_PROJECTED = ProjectionReport(after_m=float("nan"), after_rad=float("nan"))


def _same_ranges(a: JointDef, b: JointDef, tolerance: float = 1e-12) -> bool:
    """Same ranges measured from the same configuration."""
    if (a.translation_range_m, a.rotation_range_rad) != (b.translation_range_m, b.rotation_range_rad):
        return False
    if a.child2parent is None or b.child2parent is None:
        return a.child2parent is None and b.child2parent is None
    return bool(np.allclose(a.child2parent, b.child2parent, atol=tolerance))


class BulletEngine(EngineBase):
    """PyBullet (DIRECT) engine for one scene: ``PhysicsEngine`` and ``InterferenceReporting``
    (virdas_ros.physics.interface).

    Args:
        scene: the loaded scene.
        timestep_s: the physics step [s]; default the scene's, else 1 ms.
        joint_design: "projection" (design B, the default: ~1e-7 m drift, batched numpy) or "chain"
            (design A: faster, but millimetres of drift), see virdas_ros.physics.projection and .chain_design, bench/report.md
            and docs/benchmarks.md for the numbers behind the choice.
        mode: "physical" (forces, dynamics) or "geometric" (parts follow commanded displacements
            within their joints' free motion, no dynamics).
        collision_override: replace every part's collision shape (benchmarks), e.g. "hull".
        contact_tolerance_m: contact points farther apart than this are not contacts [m].
        interference: geometric mode stops a moved part at contact (Bullet's closest-point queries,
            no dynamics) instead of letting it enter another part; False lets parts pass through.
        interference_tolerance_m: the penetration a geometric motion may reach [m].
        sleeping: idle parts asleep (SleepSpec); default the scene's ``sleeping:`` section.
        pair_filtering: parts that can never touch are not collision-checked (their reaches,
            virdas_ros.core.reach); default on when sleeping is, or when the scene declares pairs.
    """

    # Caches of the sleeping state (None: to be found), set up with it and cleared as joints change.
    _awake_records: list[JointRecord] | None
    _awake_jointed: np.ndarray | None
    _joint_partners: dict[int, list[int]] | None

    def __init__(self, scene: LoadedScene, *, timestep_s: float | None = None, joint_design: str = DEFAULT_JOINT_DESIGN,
                 mode: str = "physical", collision_override: str | None = None, guard: GuardLimits = GuardLimits(),
                 contact_tolerance_m: float = 5e-4, solver_iterations: int = 50, compiled_projection: bool = True,
                 interference: bool = True, interference_tolerance_m: float = DEFAULT_TOLERANCE_M,
                 sleeping: SleepSpec | None = None, pair_filtering: bool | None = None):
        if not (isinstance(interference_tolerance_m, (int, float)) and math.isfinite(interference_tolerance_m)
                and interference_tolerance_m >= 0.0):
            raise PhysicsError(f"interference_tolerance_m {interference_tolerance_m!r}: expected a number >= 0")
        if joint_design not in JOINT_DESIGNS:
            raise PhysicsError(f"joint_design {joint_design!r}: expected one of {', '.join(JOINT_DESIGNS)}")
        timestep = timestep_s if timestep_s is not None else (scene.spec.timestep_s or DEFAULT_TIMESTEP_S)
        if not (isinstance(timestep, (int, float)) and math.isfinite(timestep) and 0 < timestep <= 0.1):
            raise PhysicsError(f"timestep_s {timestep!r}: expected a number in (0, 0.1]")
        self.scene = scene
        self.joint_design = joint_design
        self.guard = guard
        self.contact_tolerance_m = contact_tolerance_m
        self.interference = bool(interference)
        self.interference_tolerance_m = float(interference_tolerance_m)
        self.interference_bisections = DEFAULT_BISECTIONS
        self._timestep = float(timestep)
        self._time = 0.0
        self._mode = "physical"
        self.mode = mode
        state_kernel.warm_up()  # once per process: no step waits for numba
        self.client = pybullet.connect(pybullet.DIRECT)
        client = self.client
        pybullet.setGravity(*scene.spec.gravity_m_s2.tolist(), physicsClientId=client)
        pybullet.setPhysicsEngineParameter(fixedTimeStep=self._timestep, numSolverIterations=solver_iterations,
                                           numSubSteps=0, physicsClientId=client)
        self.ground_id = -1
        if scene.spec.ground.enabled:
            plane = pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=client)
            self.ground_id = pybullet.createMultiBody(0, plane, -1, [0, 0, scene.spec.ground.height_m], physicsClientId=client)
            pybullet.changeDynamics(self.ground_id, -1, lateralFriction=scene.spec.ground.friction,
                                    restitution=scene.spec.ground.restitution, physicsClientId=client)
        self.bodies: list[Body] = [create_body(client, part, collision_override) for part in scene.parts]
        self._index = {body.name: i for i, body in enumerate(self.bodies)}
        self._body_ids = [body.body_id for body in self.bodies]
        self._body_id_array = np.array(self._body_ids, dtype=np.int32)
        # pybullet's handle for the compiled state calls (None: PyBullet's per-body calls)
        self._direct_handle = self._find_direct_handle()
        self._by_id = {body.body_id: body.name for body in self.bodies}
        self._dynamic = [i for i, body in enumerate(self.bodies) if not body.fixed]
        self._dynamic_indices = np.array(self._dynamic, dtype=np.int64)
        self._part2principal_m = np.array([body.part2principal[:3, 3] for body in self.bodies]).reshape(-1, 3)
        self._part2principal_rotations = np.array([body.part2principal[:3, :3] for body in self.bodies]).reshape(-1, 3, 3)
        self._principal2part_rotations = np.array([body.principal2part[:3, :3] for body in self.bodies]).reshape(-1, 3, 3)
        self._names = tuple(body.name for body in self.bodies)
        self._fixed = tuple(body.fixed for body in self.bodies)  # as the scene says (welded parts are not)
        # Parts held by a fixed joint to a fixed (or welded) part, made static in Bullet while the joint
        # lasts: each with its moving Body and Bullet's mass and inertia diagonal to restore.
        self._welded: dict[int, tuple[Body, float, list[float]]] = {}
        self._jointed_indices: np.ndarray | None = None  # the moving bodies of a joint; None: to be found
        self._records: list[JointRecord] | None = None  # the joints with a moving part, in order; None: to be listed
        # the projection kernel's arguments for _records, found with them (None: not on the kernel)
        self._kernel_arguments: tuple | None = None
        self._surface = {part.name: (part.spec.friction_model, part.spec.friction, part.spec.restitution) for part in scene.parts}
        self._features: dict[str, MeshFeatures] = {}
        self._states = self._read_all()
        self._last_good = self._states.copy()
        self._initial_states = self._states.copy()
        self._consecutive_rollbacks = 0
        self._joints: dict[str, JointRecord] = {}
        # Each joint as it was asked for (set_joints compares new requests with these, not with the
        # realized joints, whose ranges are moved to the anchors' zero).
        self._requested_joints: dict[str, JointDef] = {}
        self._projection = ProjectionSolver(compiled=compiled_projection)  # False: its numpy path (benchmarks)
        self._chains = ChainBuilder(client)
        self._wrenches: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._displacements: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._tracker = ContactTracker()
        self._last_report = ProjectionReport()
        # Interference queries: pairs a joint has filtered (body ids), each body's bounding radius about
        # its COM [m] (a sphere test before asking Bullet), and what the last geometric step blocked.
        self._filtered_pairs: set[frozenset[int]] = set()
        self._bounding_radius_list = [self._bounding_radius(i) for i in range(len(self.bodies))]
        self._blocked: dict[str, dict[str, float]] = {}
        # The depths at the pose a geometric step left a body in, with every body's pose then: the next
        # step's start depths when nothing has moved since (a penetrating query costs Bullet's EPA).
        self._depth_cache: dict[int, tuple[np.ndarray, np.ndarray, dict[str, float]]] = {}
        self._init_sleeping(scene.spec.sleeping if sleeping is None else sleeping)
        self._init_pairs(pair_filtering)
        if scene.spec.joints:
            self.set_joints(scene.spec.joints)
        elif self._reach_filtering:
            self._update_reach_filters()
        if self._pair_targets:
            pybullet.performCollisionDetection(physicsClientId=client)
            self._apply_pair_surfaces()

    # --- the small interface -------------------------------------------------------------
    def _enter_mode(self, value: str) -> None:
        if value == "geometric" and getattr(self, "_states", None) is not None:
            self.wake()  # geometric mode writes every part each step: nothing sleeps
            self._states.linear[:] = 0.0
            self._states.angular[:] = 0.0
            self._write(self._dynamic)

    def _is_fixed(self, part: str) -> bool:
        return self._fixed[self._index[part]]

    @property
    def joints(self) -> dict[str, JointDef]:
        return {name: record.joint for name, record in self._joints.items()}

    def close(self) -> None:
        if self.client is not None and pybullet.isConnected(self.client):
            pybullet.disconnect(self.client)
        self.client = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # --- state I/O ---------------------------------------------------------------------------
    def _read_all(self) -> BodyStates:
        n = len(self.bodies)
        states = BodyStates(np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3)), np.zeros((n, 3)))
        self._read(states, list(range(n)))
        return states

    def _find_direct_handle(self) -> np.uint64 | None:
        moving = [body.body_id for body in self.bodies if not body.fixed]
        if not moving or not bullet_direct.available():
            return None
        bullet_direct.warm_up()
        step_kernel.warm_up()
        handle = bullet_direct.client_handle(self.client, moving)
        return None if handle is None else np.uint64(handle)

    # Without the compiled calls, the per-body PyBullet calls of every step take the client id
    # positionally: keyword parsing costs a sixth of each call.
    def _read(self, states: BodyStates, indices: list[int] | np.ndarray) -> None:
        """Read the bodies ``indices`` from PyBullet into ``states``."""
        if len(indices) == 0:
            return
        indices = np.asarray(indices, dtype=np.int64)
        if self._direct_handle is not None:
            self._direct(bullet_direct.read_states, "read", indices, states)
            return
        client = self.client
        ids = self._body_ids
        get_pose, get_velocity = pybullet.getBasePositionAndOrientation, pybullet.getBaseVelocity
        values: list[float] = []
        extend = values.extend
        for i in indices.tolist():
            position, quaternion = get_pose(ids[i], client)
            linear, angular = get_velocity(ids[i], client)
            extend(position)
            extend(quaternion)
            extend(linear)
            extend(angular)
        unpack_rows(np.fromiter(values, np.float64, len(values)).reshape(-1, 13), indices, states.positions,
                    states.rotations, states.linear, states.angular)

    def _direct(self, call, verb: str, indices: np.ndarray, states: BodyStates) -> None:
        """``bullet_direct.read_states`` or ``write_states`` of the bodies ``indices``; PhysicsError naming the
        first body PyBullet could not ``verb``."""
        done = call(self._direct_handle, self._body_id_array, indices, states.positions, states.rotations,
                    states.linear, states.angular)
        if done != len(indices):
            raise PhysicsError(f"PyBullet could not {verb} the state of {self.bodies[int(indices[done])].name!r}")

    def _write(self, indices: list[int] | np.ndarray, states: BodyStates | None = None) -> None:
        states = self._states if states is None else states
        if len(indices) == 0:
            return
        indices = np.asarray(indices, dtype=np.int64)
        if self._direct_handle is not None:
            self._direct(bullet_direct.write_states, "set", indices, states)
            return
        client = self.client
        ids = self._body_ids
        reset_pose, reset_velocity = pybullet.resetBasePositionAndOrientation, pybullet.resetBaseVelocity
        rows = pack_rows(indices, states.positions, states.rotations, states.linear, states.angular)
        # one list per quantity and body (four conversions, no slicing of each body's row)
        for i, position, quaternion, linear, angular in zip(indices.tolist(), rows[:, 0:3].tolist(), rows[:, 3:7].tolist(),
                                                            rows[:, 7:10].tolist(), rows[:, 10:13].tolist()):
            reset_pose(ids[i], position, quaternion, client)
            reset_velocity(ids[i], linear, angular, client)

    def _com2world(self, i: int, states: BodyStates | None = None) -> tuple[np.ndarray, np.ndarray]:
        states = self._states if states is None else states
        rotation = states.rotations[i] @ self.bodies[i].principal2part[:3, :3].T
        return states.positions[i].copy(), rotation

    def part2world(self, part: str) -> np.ndarray:
        """The part (mesh) frame in the scene frame, (4, 4)."""
        i = self.index_of(part)
        return self._states.pose(i) @ self.bodies[i].part2principal

    def com2world(self, part: str) -> np.ndarray:
        """The part's COM frame (part axes, origin at the COM) in the scene frame, (4, 4)."""
        position, rotation = self._com2world(self.index_of(part))
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rotation, position
        return pose

    def com_state(self, part: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One part's COM position [m], orientation (quaternion xyzw), linear [m/s] and angular [rad/s]
        velocity in the scene frame: what a per-step force law needs, without building every part's state."""
        i = self.index_of(part)
        position, rotation = self._com2world(i)
        return (position, matrices_to_quaternions(rotation[None])[0], self._states.linear[i].copy(),
                self._states.angular[i].copy())

    def part_states(self) -> list[PartState]:
        constrained = self._constrained_parts()
        result = []
        for i, body in enumerate(self.bodies):
            position, rotation = self._com2world(i)
            fixed = self._fixed[i]
            result.append(PartState(body.name, position, Rotation.from_matrix(rotation).as_quat(),
                                    self._states.linear[i].copy(), self._states.angular[i].copy(),
                                    fixed, fixed or body.name in constrained))
        return result

    def part_outputs(self) -> PartOutputs:
        """``part_states`` and every ``part2world`` in one batch: the frames computed and converted once."""
        states = self._states
        positions, rotations = frames(states.positions, states.rotations, self._part2principal_m,
                                      self._part2principal_rotations)
        constrained = self._constrained_parts()
        return PartOutputs(self._names, positions, matrices_to_quaternions(rotations), states.positions.copy(),
                           states.linear.copy(), states.angular.copy(), self._fixed,
                           tuple(fixed or name in constrained for name, fixed in zip(self._names, self._fixed)))

    def _constrained_parts(self) -> set[str]:
        names = set()
        for record in self._joints.values():
            names.update({record.joint.parent, record.joint.child})
        names.update(self._contact_parts)
        return names

    _contact_parts: frozenset[str] = frozenset()

    def get_state(self) -> EngineState:
        names, positions, quaternions = [], [], []
        for i, body in enumerate(self.bodies):
            position, rotation = self._com2world(i)
            names.append(body.name)
            positions.append(position)
            quaternions.append(Rotation.from_matrix(rotation).as_quat())
        return EngineState(self._time, tuple(names), np.array(positions), np.array(quaternions),
                           self._states.linear.copy(), self._states.angular.copy())

    def set_state(self, state: EngineState) -> None:
        """Restore a snapshot from ``get_state`` (same parts); joints keep their anchors."""
        if tuple(state.names) != self.part_names:
            raise PhysicsError(f"set_state: the snapshot's parts {list(state.names)} "
                               f"differ from the scene's {list(self.part_names)}")
        arrays = (state.positions_m, state.quaternions_xyzw, state.linear_m_s, state.angular_rad_s)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise PhysicsError("set_state: the snapshot holds non-finite values")
        for i, body in enumerate(self.bodies):
            if body.fixed:
                continue
            rotation_com = Rotation.from_quat(state.quaternions_xyzw[i]).as_matrix()
            self._states.rotations[i] = rotation_com @ body.principal2part[:3, :3]
            self._states.positions[i] = state.positions_m[i]
            self._states.linear[i] = state.linear_m_s[i]
            self._states.angular[i] = state.angular_rad_s[i]
        self._time = float(state.time_s)
        self.wake()  # a restored state is a new situation; sleeping is not part of the snapshot
        self._write(self._dynamic)
        self._resync_chains()
        self._last_good = self._states.copy()
        self._depth_cache = {}

    # --- inputs ------------------------------------------------------------------------------
    def apply_wrench(self, part: str, force_world_n, torque_world_nm) -> None:
        """Add a force [N] and torque [N m] (scene frame) at the part's COM for the next step."""
        self._add_wrench(self.index_of(part, "apply_wrench"), part, force_world_n, torque_world_nm)

    def _add_wrench(self, i: int, part: str, force_world_n, torque_world_nm) -> None:
        force = checked_vector(force_world_n, "apply_wrench", part, "force")
        torque = checked_vector(torque_world_nm, "apply_wrench", part, "torque")
        if self._sleep.enabled and self._asleep[i]:
            self._wake_indices([i])
        previous = self._wrenches.get(i)
        self._wrenches[i] = (force.copy(), torque.copy()) if previous is None else (previous[0] + force, previous[1] + torque)

    def apply_wrench_com(self, part: str, force_com_n, torque_com_nm) -> None:
        """``apply_wrench`` with force and torque given in the part's COM frame (the hand-wrench convention)."""
        i = self.index_of(part, "apply_wrench")
        fx, fy, fz = checked_vector(force_com_n, "apply_wrench", part, "force").tolist()
        tx, ty, tz = checked_vector(torque_com_nm, "apply_wrench", part, "torque").tolist()
        # turned by the COM frame's axes (the state rotation times principal2part's transposed), compiled: two
        # numpy products of 3x3 arrays cost more than the rest of the call
        world = com_wrench_to_world(self._states.rotations, self._principal2part_rotations, i, fx, fy, fz, tx, ty, tz)
        self._add_wrench(i, part, world[0], world[1])

    def command_displacement(self, part: str, translation_world_m, rotation_world_rad) -> None:
        """Geometric mode: move the part by this much (scene frame, rotation about its COM) at the next
        step, within its joints' free motion."""
        i = self.index_of(part, "command_displacement")
        translation = checked_vector(translation_world_m, "command_displacement", part, "translation")
        rotation = checked_vector(rotation_world_rad, "command_displacement", part, "rotation")
        if self._asleep[i]:
            self._wake_indices([i])
        previous = self._displacements.get(i, (np.zeros(3), np.zeros(3)))
        self._displacements[i] = (previous[0] + translation, previous[1] + rotation)

    # --- joints ------------------------------------------------------------------------------
    def set_joints(self, joints: Iterable[JointDef]) -> JointChanges:
        """Make the engine's joints exactly ``joints``: add new ones, keep or update existing ones, remove the rest.

        Validated first: a bad joint raises PhysicsError and nothing changes.
        """
        joints = self._validated_joints(joints)
        wanted = {joint.name: joint for joint in joints}
        removed = [name for name in self._joints if name not in wanted]
        for name in removed:
            self.remove_joint(name)
        added, changed = [], []
        for joint in joints:
            record = self._joints.get(joint.name)
            if record is not None and same_joint_geometry(record.joint, joint):
                if not _same_ranges(self._requested_joints.get(joint.name, record.joint), joint):
                    self._wake_joint(record)
                    record.joint = self._ranges_from_anchors(record, joint)  # ranges changed: keep the anchors
                    self._requested_joints[joint.name] = joint
                    self._records = None
                    self._awake_records = None
                    if record.chain is not None:
                        self._chains.remove(record.chain)
                        record.chain = self._chains.build(record, self._states, self.bodies)
                    changed.append(joint.name)
                continue
            if record is not None:
                self.remove_joint(joint.name)
                changed.append(joint.name)
            else:
                added.append(joint.name)
            self.add_joint(joint)
        if (added or changed or removed) and self._reach_filtering:
            self._update_reach_filters()
        return JointChanges(tuple(added), tuple(changed), tuple(removed))

    def add_joint(self, joint: JointDef) -> None:
        """Form a joint at the parts' current poses (state carried over: no jump)."""
        self.validate_joint(joint)
        if joint.name in self._joints:
            raise PhysicsError(f"joint {joint.name!r} exists already")
        child = self._index[joint.child]
        parent = None if joint.parent == WORLD else self._index[joint.parent]
        parent_pose = self._states.pose(parent)
        child_pose = self._seated_pose(joint, parent, child)
        anchor2world = anchor_frame_world(joint, child_pose[:3, 3])
        record = JointRecord(joint, parent, child, np.linalg.inv(parent_pose) @ anchor2world,
                             np.linalg.inv(child_pose) @ anchor2world)
        record.joint = self._ranges_from_anchors(record, joint)
        self._requested_joints[joint.name] = joint
        self._wake_joint(record)
        if self.joint_design == "chain":
            record.chain = self._chains.build(record, self._states, self.bodies)
        self._joints[joint.name] = record
        self._jointed_indices = None
        self._records = None
        self._awake_records = None
        self._joint_partners = None
        if joint.type in CONTACT_FREE_JOINTS:
            self._set_collision(record, enabled=False)
        self._update_welds()
        if self._reach_filtering:
            self._update_reach_filters()

    def _wake_joint(self, record: JointRecord) -> None:
        """A joint formed, changed or removed wakes its parts (and what they touch)."""
        self._wake_indices([i for i in (record.parent_index, record.child_index) if i is not None])

    def _seated_pose(self, joint: JointDef, parent: int | None, child: int) -> np.ndarray:
        """The child's state pose at which the joint is formed: where the DOF analysis seated it
        (``joint.child2parent``) if that is within SNAP_LIMITS of where it is, else where it is.

        A relation is captured within a tolerance (a peg 0.8 mm above the hole's bottom); forming
        the joint there would lock that gap in, so the joint's own correction closes it instead.
        """
        child_pose = self._states.pose(child)
        if joint.child2parent is None:
            return child_pose
        parent_part2world = np.eye(4) if parent is None else self._states.pose(parent) @ self.bodies[parent].part2principal
        seated = parent_part2world @ joint.child2parent @ np.linalg.inv(self.bodies[child].part2principal)
        offset_m = float(np.linalg.norm(seated[:3, 3] - child_pose[:3, 3]))
        angle_rad = float(Rotation.from_matrix(seated[:3, :3] @ child_pose[:3, :3].T).magnitude())
        if offset_m <= SNAP_LIMITS[0] and angle_rad <= SNAP_LIMITS[1]:
            return seated
        return child_pose

    def _ranges_from_anchors(self, record: JointRecord, joint: JointDef) -> JointDef:
        """``joint`` realized on ``record``'s anchors: its ranges measured from their zero.

        A JointDef with ``child2parent`` (a JointSpec's) measures its ranges from that configuration,
        but the anchors are where the joint formed (the child too far from it to snap) or formed
        earlier (kept when only the ranges change): the ranges move by that configuration's
        coordinates in the anchors.
        """
        if joint.child2parent is None or (joint.translation_range_m is None and joint.rotation_range_rad is None):
            return joint
        # Realized ranges are measured from the anchors: the configuration they were measured from goes.
        realized = dataclasses.replace(joint, child2parent=None)
        parent = record.parent_index
        parent_pose = self._states.pose(parent)
        parent_part2world = np.eye(4) if parent is None else parent_pose @ self.bodies[parent].part2principal
        child_pose = parent_part2world @ joint.child2parent @ np.linalg.inv(self.bodies[record.child_index].part2principal)
        at = joint_coordinates(joint.type, parent_pose @ record.anchor2parent, child_pose @ record.anchor2child)

        def moved(bounds, offset):
            return None if bounds is None else (bounds[0] + offset, bounds[1] + offset)
        return dataclasses.replace(realized, rotation_range_rad=moved(joint.rotation_range_rad, at.get("rotation_rad", 0.0)),
                                   translation_range_m=moved(joint.translation_range_m, at.get("translation_m", 0.0)))

    def remove_joint(self, name: str) -> None:
        self._requested_joints.pop(name, None)
        record = self._joints.pop(name, None)
        if record is None:
            raise PhysicsError(f"remove_joint: no joint named {name!r}")
        self._wake_joint(record)
        self._jointed_indices = None
        self._records = None
        self._awake_records = None
        self._joint_partners = None
        if record.chain is not None:
            self._chains.remove(record.chain)
        if not any({r.parent_index, r.child_index} == {record.parent_index, record.child_index}
                   and r.joint.type in CONTACT_FREE_JOINTS for r in self._joints.values()):
            self._set_collision(record, enabled=True)
        self._update_welds()
        if self._reach_filtering:
            self._update_reach_filters()

    # --- welds: a part fixed to a fixed part is static ---------------------------------------
    def _update_welds(self) -> None:
        """Make static in Bullet every part a fixed joint holds to a fixed part, the world or a part so held
        (the projection would undo every motion of it each step: reading, projecting and writing it costs
        more than Bullet's own step of it), and make moving again those no longer so held."""
        if self.joint_design != "projection":
            return
        static = {i for i, fixed in enumerate(self._fixed) if fixed}
        welded: set[int] = set()
        grown = True
        while grown:
            grown = False
            for record in self._joints.values():
                if record.joint.type != "fixed":
                    continue
                ends = (record.parent_index, record.child_index)
                held = [i for i in ends if i is not None and i not in static and i not in welded]
                if len(held) == 1 and all(i is None or i in static or i in welded for i in ends if i != held[0]):
                    welded.add(held[0])
                    grown = True
        if welded == set(self._welded):
            return
        client = self.client
        for i in sorted(set(self._welded) - welded):
            body, mass_kg, inertia = self._welded.pop(i)
            self.bodies[i] = body
            pybullet.changeDynamics(body.body_id, -1, mass=mass_kg, localInertiaDiagonal=inertia, physicsClientId=client)
            if self._sleep.enabled:
                pybullet.changeDynamics(body.body_id, -1, activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING,
                                        sleepThreshold=self._sleep.linear_m_s ** 2, physicsClientId=client)
        for i in sorted(welded - set(self._welded)):
            body = self.bodies[i]
            mass_kg, _, inertia = pybullet.getDynamicsInfo(body.body_id, -1, physicsClientId=client)[:3]
            self._welded[i] = (body, mass_kg, list(inertia))
            self.bodies[i] = dataclasses.replace(body, fixed=True, mass_kg=0.0, inverse_mass_per_kg=0.0,
                                                 inverse_inertia_principal=np.zeros(3))
            for states in (self._states, self._last_good):
                states.linear[i] = 0.0
                states.angular[i] = 0.0
            pybullet.resetBaseVelocity(body.body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], client)
            pybullet.changeDynamics(body.body_id, -1, mass=0.0, physicsClientId=client)
            if self._sleep.enabled:
                self._asleep[i] = False
        self._dynamic = [i for i, body in enumerate(self.bodies) if not body.fixed]
        self._dynamic_indices = np.array(self._dynamic, dtype=np.int64)
        self._projection.forget_plans()  # a plan knows which bodies move
        self._jointed_indices = None
        self._records = None
        self._joint_partners = None
        if self._sleep.enabled:
            self._awake_changed()

    @property
    def welded_parts(self) -> tuple[str, ...]:
        """The parts static while a fixed joint holds them to a fixed part (or to the world)."""
        return tuple(self._names[i] for i in sorted(self._welded))

    def _set_collision(self, record: JointRecord, enabled: bool) -> None:
        """No contacts between the faces a joint mates: filter the pair (the world is the ground plane).

        Only CONTACT_FREE_JOINTS filter the pair: PyBullet filters whole bodies, not faces, and
        a joint that slides along an axis (a peg on the insert's cylindrical joint) must keep
        meeting the faces it has not mated (the hole's bottom).
        """
        child_id = self.bodies[record.child_index].body_id
        parent_id = self.ground_id if record.parent_index is None else self.bodies[record.parent_index].body_id
        if parent_id >= 0:
            self._filter_pair(parent_id, child_id, "joint", not enabled)

    def joint_errors(self) -> dict[str, tuple[float, float]]:
        """Current violation of every joint: (translation [m], rotation [rad])."""
        return {name: joint_errors(record, self._states) for name, record in self._joints.items()}

    def joint_coordinates(self, name: str) -> dict[str, float]:
        """A joint's coordinates measured from its formation (see core.joint_motion.joint_coordinates)."""
        record = self._joints.get(name)
        if record is None:
            raise PhysicsError(f"joint_coordinates: no joint named {name!r}")
        parent_anchor, child_anchor = joint_anchor_poses(record, self._states)
        return joint_coordinates(record.joint.type, parent_anchor, child_anchor)

    def _resync_chains(self) -> None:
        for record in self._joints.values():
            if record.chain is not None:
                self._chains.sync(record, record.chain, self._states)

    # --- stepping ----------------------------------------------------------------------------
    def step(self, steps: int = 1) -> StepResult:
        """Advance ``steps`` timesteps; a diverging step is rolled back and ends the call early."""
        for done in range(1, self._checked_steps(steps) + 1):
            # Every step: one compiled pass tests the moving bodies and keeps the state as the last
            # good one (the projection's compiled step does it: kept True or False); the diagnosis
            # (_check_guard) only on a failure.
            kept: bool | None = None
            if self._mode == "geometric":
                self._step_geometric()
            else:
                kept = self._step_physical()
            states, good = self._states, self._last_good
            if kept is None:
                kept = keep_if_good(self._dynamic_indices, states.positions, states.rotations, states.linear,
                                    states.angular, good.positions, good.rotations, good.linear, good.angular,
                                    *self._guard_squares())
            if not kept:
                bad = self._check_guard()
                if bad is not None:
                    message, parts = bad
                    self._rollback(parts)
                    return StepResult(False, self._time, done, True, message, parts)
                copy_states(states.positions, states.rotations, states.linear, states.angular,
                            good.positions, good.rotations, good.linear, good.angular)
            self._time += self._timestep
            self._consecutive_rollbacks = 0
        return StepResult(True, self._time, steps, joint_error_m=self._last_report.after_m,
                          joint_error_rad=self._last_report.after_rad)

    def _step_physical(self) -> bool | None:
        """One dynamics step; True or False when it ran the guard's test (state kept, test failed), None when not."""
        client = self.client
        sleeping = self._sleep.enabled
        pushed: set[int] = set()
        if sleeping:
            pushed = set(self._wrenches)
            for i in pushed:  # Bullet's own sleeping (below the threshold for 2 s) ignores forces
                pybullet.changeDynamics(self.bodies[i].body_id, -1, activationState=pybullet.ACTIVATION_STATE_WAKE_UP,
                                        physicsClientId=client)
            if self._asleep.any():
                self._wake_touched()
        if self._pair_targets:
            self._apply_pair_surfaces()
        for i, (force, torque) in self._wrenches.items():
            body_id = self._body_ids[i]
            pybullet.applyExternalForce(body_id, -1, force.tolist(), self._states.positions[i].tolist(),
                                        pybullet.WORLD_FRAME, client)
            x, y, z = torque.tolist()
            if x or y or z:  # a zero torque adds nothing to Bullet's (and wakes nothing)
                pybullet.applyExternalTorque(body_id, -1, [x, y, z], pybullet.WORLD_FRAME, client)
        self._wrenches.clear()
        self._displacements.clear()
        pybullet.stepSimulation(client)
        if sleeping:
            self._read(self._states, self._awake_dynamic)
            if self.joint_design == "projection" and self._joints:
                records, jointed = self._records_to_project()
                self._last_report = self._projection.project(records, self._states, self.bodies, self._timestep)
                self._write(jointed)
            else:
                self._last_report = _NOT_PROJECTED
            self._update_sleep(pushed)
            return None
        all_records = self._projected_records() if self.joint_design == "projection" else []
        if not all_records:
            self._read(self._states, self._dynamic_indices)
            self._last_report = _NOT_PROJECTED
            return None
        if self._jointed_indices is None:
            moving = {i for r in all_records for i in (r.parent_index, r.child_index)
                      if i is not None and not self.bodies[i].fixed}
            self._jointed_indices = np.array(sorted(moving), dtype=np.int64)
        states = self._states
        if self._kernel_arguments is not None:  # read, projection, write-back and guard in one compiled call
            good = self._last_good
            try:
                done, before_m, before_rad, guard = step_kernel.read_project_write(
                    self._direct_handle, self._body_id_array, self._dynamic_indices, self._jointed_indices,
                    states.rotations, states.positions, states.linear, states.angular, *self._kernel_arguments,
                    self._timestep, self._projection.regularization, good.positions, good.rotations, good.linear,
                    good.angular, *self._guard_squares())
            except np.linalg.LinAlgError:  # singular: nothing projected or written
                done, guard = NOT_FINITE, step_kernel.NOT_TESTED
            if done == PROJECTED:  # as ProjectionSolver.project reports it (not measured after)
                self._last_report = ProjectionReport(before_m, before_rad, math.nan, math.nan)
                return guard == step_kernel.KEPT
            if done in (NO_ROWS, NO_MOBILE):
                self._last_report = ProjectionReport(before_m, before_rad)
                return guard == step_kernel.KEPT
            if done in (step_kernel.READ_FAILED, step_kernel.WRITE_FAILED):
                raise PhysicsError("PyBullet could not read or set the state of a moving part")
            # NOT_FINITE: the projection's numpy path on the states as read (it carries NaN on to the guard)
        else:
            self._read(states, self._dynamic_indices)
        self._last_report = self._projection.project(all_records, states, self.bodies, self._timestep)
        self._write(self._jointed_indices)
        return None

    def _projected_records(self) -> list[JointRecord]:
        """The joints with a moving part (a welded part's joint moves nothing), found once per set of joints
        with the projection kernel's arguments for them."""
        if self._records is None:
            self._records = [r for r in self._joints.values()
                             if any(i is not None and not self.bodies[i].fixed for i in (r.parent_index, r.child_index))]
            self._kernel_arguments = None if self._direct_handle is None or not self._records else \
                self._projection.kernel_arguments(self._records, self.bodies, len(self.bodies))
        return self._records

    def _step_geometric(self) -> None:
        """Move commanded parts within their joints' free motion, stopped at contact; no dynamics."""
        self._wrenches.clear()
        self._blocked = {}
        for i, (translation, rotation) in self._displacements.items():
            if self.bodies[i].fixed:
                continue
            records = [r for r in self._joints.values() if i in (r.parent_index, r.child_index)]
            com = self._states.positions[i].copy()
            start_rotation = self._states.rotations[i].copy()
            twist = self._free_twist(i, records, np.concatenate([rotation, translation]))
            self._states.rotations[i] = rotation_matrix(twist[:3]) @ start_rotation
            self._states.positions[i] = com + twist[3:]
            self._settle_joints(i, records, passes=3)
            if self.interference:
                self._stop_at_contact(i, records, com, start_rotation)
        self._displacements.clear()
        self._states.linear[:] = 0.0
        self._states.angular[:] = 0.0
        self._write(self._dynamic)
        self._resync_chains()

    def _free_twist(self, i: int, records: list[JointRecord], twist: np.ndarray) -> np.ndarray:
        """``twist`` (6,: rotation, translation at the COM) projected onto body i's joints' free motion now."""
        com = self._states.positions[i]
        rows = []
        for record in records:
            parent_anchor = self._states.pose(record.parent_index) @ record.anchor2parent
            child_anchor = self._states.pose(record.child_index) @ record.anchor2child
            _, joint_rows = equality_rows(record.joint.type, parent_anchor, child_anchor)
            if joint_rows.size:
                rows.append(shift_rows(joint_rows, child_anchor[:3, 3], com))
        stacked = np.vstack(rows) if rows else np.zeros((0, 6))
        return project_twist(twist, stacked, max(self.bodies[i].size_m, 1e-3))

    def _settle_joints(self, i: int, records: list[JointRecord], passes: int) -> None:
        """Remove the second-order drift of a finite motion from body i's joints, and clamp their ranges."""
        for done in range(passes if records else 0):
            self._last_report = self._projection.project(records, self._states, self.bodies, self._timestep,
                                                         velocities=False, mobile={i})
            # A pass after the first that found the joints held (a motion along their free directions)
            # leaves nothing for the next one: each costs as much as Bullet's queries of a step.
            if done and self._last_report.before_m < 1e-12 and self._last_report.before_rad < 1e-12:
                break

    # --- interference (geometric mode) -------------------------------------------------------
    def _bounding_radius(self, i: int) -> float:
        """Radius [m] about body i's COM of a sphere holding its collision shape (from Bullet's AABB)."""
        lower, upper = (np.array(v) for v in pybullet.getAABB(self.bodies[i].body_id, physicsClientId=self.client))
        corners = np.array([[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1]) for z in (lower[2], upper[2])])
        return float(np.max(np.linalg.norm(corners - self._states.positions[i], axis=1)))

    def _depths_at(self, i: int, position_m: np.ndarray, rotation: np.ndarray) -> dict[str, tuple[float, np.ndarray]]:
        """Body i placed at this COM pose (state rotation): the penetration [m] into each part (or "world")
        it overlaps, with the unit normal from that one towards it at the deepest point. Leaves body i there."""
        client = self.client
        body_id = self.bodies[i].body_id
        pybullet.resetBasePositionAndOrientation(body_id, position_m.tolist(),
                                                 matrices_to_quaternions(rotation[None])[0].tolist(),
                                                 physicsClientId=client)
        # Python floats: a numpy reduction per body would cost more than Bullet's query it avoids
        x, y, z = position_m.tolist()
        reach_m = self._bounding_radius_list[i] + self.interference_tolerance_m
        candidates = []
        if self.ground_id >= 0 and z - reach_m <= self.scene.spec.ground.height_m:
            candidates.append((WORLD, self.ground_id))
        for j, ((xj, yj, zj), radius_m) in enumerate(zip(self._states.positions.tolist(), self._bounding_radius_list)):
            if j != i and (xj - x) ** 2 + (yj - y) ** 2 + (zj - z) ** 2 <= (reach_m + radius_m) ** 2:
                candidates.append((self._names[j], self.bodies[j].body_id))
        found = {}
        for name, other_id in candidates:
            if frozenset((body_id, other_id)) in self._filtered_pairs:
                continue
            points = pybullet.getClosestPoints(body_id, other_id, 0.0, physicsClientId=client)
            if points:
                deepest = min(points, key=lambda point: point[8])
                if deepest[8] < 0.0:
                    found[name] = (-float(deepest[8]), np.array(deepest[7]))
        return found

    def _stop_at_contact(self, i: int, records: list[JointRecord], start_m: np.ndarray, start_rotation: np.ndarray) -> None:
        """Keep body i's step (from the start pose to the state pose) out of the other parts: stop it
        at contact (bisection of the step) and slide what is left along the contacts, in its joints."""
        tolerance_m = self.interference_tolerance_m
        states = self._states
        end_m, end_rotation = states.positions[i].copy(), states.rotations[i].copy()
        end_depths = self._depths_at(i, end_m, end_rotation)
        if all(depth <= tolerance_m for depth, _ in end_depths.values()):
            return
        start_depths = self._cached_depths(i, start_m, start_rotation)
        if start_depths is None:
            start_depths = {name: depth for name, (depth, _) in self._depths_at(i, start_m, start_rotation).items()}
        allowed = allowed_depths(start_depths, tolerance_m)
        end_depths_m = {name: depth for name, (depth, _) in end_depths.items()}
        if within(end_depths_m, allowed, tolerance_m):
            return
        self._blocked[self.bodies[i].name] = {name: depth for name, depth in end_depths_m.items()
                                              if depth > allowed.get(name, tolerance_m)}
        normals = [normal for name, (depth, normal) in end_depths.items() if depth > allowed.get(name, tolerance_m)]

        def free_at(position_m: np.ndarray, rotation: np.ndarray) -> bool:
            depths = self._depths_at(i, position_m, rotation)
            blocking = [normal for name, (depth, normal) in depths.items() if depth > allowed.get(name, tolerance_m)]
            if blocking:
                normals[:] = blocking  # the contacts nearest the stop: those the rest slides along
            return not blocking

        # Depths grow about linearly along a step (a face met by a translation): the linear estimate
        # is tried first, and a part held against a face (the usual blocked step) costs no bisection.
        guess = secant_fraction(start_depths, end_depths_m, allowed, tolerance_m)
        translation_m = end_m - start_m
        if guess > 0.0:
            translation_m, turn_rad = motion_between(start_m, start_rotation, end_m, end_rotation)
            fraction = largest_free_fraction(
                lambda s: free_at(*interpolate_pose(start_m, start_rotation, translation_m, turn_rad, s)),
                self.interference_bisections, guess)
            states.positions[i], states.rotations[i] = interpolate_pose(
                start_m, start_rotation, translation_m, turn_rad, fraction)
        else:
            fraction = 0.0
            states.positions[i], states.rotations[i] = start_m, start_rotation
        # The rest of the translation along the contacts, within the joints (a peg's tip on a hole's chamfer).
        rest_m = slide_translation((1.0 - fraction) * translation_m, normals)
        if float(np.linalg.norm(rest_m)) > 1e-9:
            rest_m = self._free_twist(i, records, np.concatenate([np.zeros(3), rest_m]))[3:]
        slid = 0.0
        if float(np.linalg.norm(rest_m)) > 1e-9:
            stop_m, stop_rotation = states.positions[i].copy(), states.rotations[i].copy()
            slid = 1.0 if free_at(stop_m + rest_m, stop_rotation) else largest_free_fraction(
                lambda s: free_at(stop_m + s * rest_m, stop_rotation), self.interference_bisections)
            states.positions[i] = stop_m + slid * rest_m
        if fraction > 0.0 or slid > 0.0:  # stopped where it started: its joints hold already
            self._settle_joints(i, records, passes=1)
        else:
            self._cache_depths(i, start_depths)

    def _cache_depths(self, i: int, depths_m: dict[str, float]) -> None:
        self._depth_cache = {i: (self._states.positions.copy(), self._states.rotations.copy(), dict(depths_m))}

    def _cached_depths(self, i: int, position_m: np.ndarray, rotation: np.ndarray) -> dict[str, float] | None:
        """Body i's depths cached at this pose, if every body is where it was then; else None."""
        cached = self._depth_cache.get(i)
        if cached is None:
            return None
        positions, rotations, depths_m = cached
        # every body as the state has it, body i at the step's start
        now_positions, now_rotations = self._states.positions.copy(), self._states.rotations.copy()
        now_positions[i], now_rotations[i] = position_m, rotation
        if not (np.array_equal(positions, now_positions) and np.array_equal(rotations, now_rotations)):
            return None
        return dict(depths_m)

    def blocked(self) -> dict[str, dict[str, float]]:
        """What the last geometric step stopped at contact: moved part -> {part or "world" it would have
        entered: the depth [m] its commanded pose had}."""
        return {part: dict(others) for part, others in self._blocked.items()}

    def penetration(self, part: str, com_position_m, com_quat_xyzw) -> dict[str, float]:
        """The depth [m] by which ``part`` with its COM frame at this pose (scene frame) would enter each
        part (or "world") it would overlap; the part stays where it is."""
        i = self.index_of(part, "penetration")
        position_m = checked_vector(com_position_m, "penetration", part, "position")
        quaternion = np.asarray(com_quat_xyzw, dtype=float)
        if quaternion.shape != (4,) or not np.all(np.isfinite(quaternion)) or np.linalg.norm(quaternion) < 1e-9:
            raise PhysicsError(f"penetration {part!r}: expected a finite quaternion xyzw, got {quaternion.tolist()}")
        rotation = Rotation.from_quat(quaternion).as_matrix() @ self.bodies[i].principal2part[:3, :3]
        depths = {name: depth for name, (depth, _) in self._depths_at(i, position_m, rotation).items()}
        self._write([i])
        return depths

    _squared_guard: tuple[GuardLimits, tuple[float, float, float]] | None = None

    def _guard_squares(self) -> tuple[float, float, float]:
        """The guard's bounds squared (speed, spin, distance), as the compiled test takes them."""
        cached = self._squared_guard
        if cached is None or cached[0] is not self.guard:
            guard = self.guard
            cached = self._squared_guard = (guard, (float(guard.max_speed_m_s) ** 2, float(guard.max_spin_rad_s) ** 2,
                                                    float(guard.max_distance_m) ** 2))
        return cached[1]

    def _check_guard(self) -> tuple[str, tuple[str, ...]] | None:
        states = self._states
        dynamic = self._dynamic
        if not dynamic:
            return None
        if guard_ok(self._dynamic_indices, states.positions, states.rotations, states.linear, states.angular,
                    *self._guard_squares()):
            return None
        finite = (np.isfinite(states.positions[dynamic]).all(axis=1) & np.isfinite(states.linear[dynamic]).all(axis=1)
                  & np.isfinite(states.angular[dynamic]).all(axis=1) & np.isfinite(states.rotations[dynamic]).all(axis=(1, 2)))
        if not finite.all():
            names = tuple(self.bodies[dynamic[k]].name for k in np.flatnonzero(~finite))
            return f"non-finite state of {', '.join(names)} at t = {self._time:.6f} s", names
        speed = np.linalg.norm(states.linear[dynamic], axis=1)
        spin = np.linalg.norm(states.angular[dynamic], axis=1)
        distance = np.linalg.norm(states.positions[dynamic], axis=1)
        exploding = ((speed > self.guard.max_speed_m_s) | (spin > self.guard.max_spin_rad_s)
                     | (distance > self.guard.max_distance_m))
        if exploding.any():
            k = int(np.flatnonzero(exploding)[0])
            names = tuple(self.bodies[dynamic[j]].name for j in np.flatnonzero(exploding))
            return (f"exploding state of {', '.join(names)} at t = {self._time:.6f} s "
                    f"(speed {speed[k]:.3g} m/s, spin {spin[k]:.3g} rad/s, distance {distance[k]:.3g} m)"), names
        return None

    def _rollback(self, parts: tuple[str, ...] = ()) -> None:
        """Back to the last good state. If that state fails again and again (a part at the guard's
        bound at speed), the parts involved are put back where the scene started them, at rest,
        so that the loop does not stay stuck on one instant."""
        self._consecutive_rollbacks += 1
        if self._consecutive_rollbacks >= RESPAWN_AFTER_ROLLBACKS and parts:
            for name in parts:
                i = self._index.get(name)
                if i is None:
                    continue
                for array, initial in ((self._last_good.positions, self._initial_states.positions),
                                       (self._last_good.rotations, self._initial_states.rotations)):
                    array[i] = initial[i]
                self._last_good.linear[i] = 0.0
                self._last_good.angular[i] = 0.0
            self._consecutive_rollbacks = 0
        self._states = self._last_good.copy()
        self._wrenches.clear()
        self._displacements.clear()
        self.wake()
        self._write(self._dynamic)
        self._resync_chains()

    # --- idle parts asleep ---------------------------------------------------------------------
    def _init_sleeping(self, spec: SleepSpec) -> None:
        """Bullet's sleeping, driven by the engine: the engine decides when a part sleeps (its own
        thresholds, with the parts it could touch or is jointed to) and wakes it, so that it need
        not read, project or write a sleeping part at all."""
        self._sleep = spec
        n = len(self.bodies)
        self._asleep = np.zeros(n, dtype=bool)
        self._quiet_s = np.zeros(n)
        self._awake_dynamic = self._dynamic_indices
        self._awake_records = None
        self._awake_jointed = None
        self._index_of_id = {body.body_id: i for i, body in enumerate(self.bodies)}
        self._joint_partners = None
        self._steps_to_sleep_check = 0
        if not spec.enabled:
            return
        for i in self._dynamic:
            # Bullet wakes a sleeping body whose v^2 + w^2 (summed) reaches sleepThreshold, and
            # sleeps one below it for 2 s: the engine's linear threshold squared keeps a body the
            # engine put to sleep asleep and Bullet from sleeping one the engine has not.
            pybullet.changeDynamics(self.bodies[i].body_id, -1, activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING,
                                    sleepThreshold=spec.linear_m_s ** 2, physicsClientId=self.client)

    @property
    def sleeping_enabled(self) -> bool:
        return self._sleep.enabled

    @property
    def asleep_parts(self) -> tuple[str, ...]:
        """The parts asleep now (not simulated until something wakes them)."""
        return tuple(self._names[i] for i in np.flatnonzero(self._asleep))

    def _neighbours(self, i: int) -> list[int]:
        """The dynamic bodies whose bounding boxes overlap body i's (Bullet's island links) or that share a joint."""
        result = [j for j in (self._index_of_id.get(body_id) for body_id in self._broadphase_neighbours(i))
                  if j is not None and j != i and not self.bodies[j].fixed]
        if self._joint_partners is None:
            partners: dict[int, list[int]] = {}
            for record in self._joints.values():
                ends = [k for k in (record.parent_index, record.child_index) if k is not None and not self.bodies[k].fixed]
                for k in ends:
                    partners.setdefault(k, []).extend(e for e in ends if e != k)
            self._joint_partners = partners
        return result + self._joint_partners.get(i, [])

    def _broadphase_neighbours(self, i: int) -> list[int]:
        """The body ids whose broadphase boxes overlap body i's (the ground and fixed parts included)."""
        lower, upper = pybullet.getAABB(self.bodies[i].body_id, physicsClientId=self.client)
        # the stored boxes are widened already: widening the query too gives Bullet's box-to-box test
        lower = [v - BROADPHASE_WIDENING_M for v in lower]
        upper = [v + BROADPHASE_WIDENING_M for v in upper]
        found = pybullet.getOverlappingObjects(lower, upper, physicsClientId=self.client) or ()
        return [body_id for body_id, _ in found]

    def _island(self, i: int) -> list[int]:
        """Body i and every dynamic body linked to it through overlaps and joints."""
        seen, frontier = {i}, [i]
        while frontier:
            for j in self._neighbours(frontier.pop()):
                if j not in seen:
                    seen.add(j)
                    frontier.append(j)
        return sorted(seen)

    def _awake_changed(self) -> None:
        self._awake_dynamic = self._dynamic_indices[~self._asleep[self._dynamic_indices]]
        self._awake_records = None
        self._awake_jointed = None

    def wake(self, parts: Iterable[str] | None = None) -> None:
        """Wake these parts (every part: None), with the parts they touch or are jointed to."""
        if not self._sleep.enabled:
            return
        indices = range(len(self.bodies)) if parts is None else [self.index_of(p, "wake") for p in parts]
        self._wake_indices([i for i in indices if self._asleep[i]])

    def _wake_indices(self, indices: Iterable[int]) -> None:
        frontier = [i for i in indices if self._asleep[i]]
        changed = False
        while frontier:
            i = frontier.pop()
            if not self._asleep[i]:
                continue
            self._asleep[i] = False
            self._quiet_s[i] = 0.0
            changed = True
            pybullet.changeDynamics(self.bodies[i].body_id, -1, activationState=pybullet.ACTIVATION_STATE_WAKE_UP,
                                    physicsClientId=self.client)
            frontier += [j for j in self._neighbours(i) if self._asleep[j]]
        if changed:
            self._awake_changed()

    def _wake_touched(self) -> None:
        """Wake the sleeping parts an awake part's bounding box reaches (Bullet would merge their islands)."""
        touched = [j for i in self._awake_dynamic.tolist() for j in self._neighbours(i) if self._asleep[j]]
        if touched:
            self._wake_indices(touched)

    def _update_sleep(self, pushed: set[int]) -> None:
        """Count how long each awake part has been still; put islands still for ``after_s`` to sleep."""
        spec = self._sleep
        awake = self._awake_dynamic
        if awake.size == 0:
            return
        states = self._states
        still = ((np.einsum("ij,ij->i", states.linear[awake], states.linear[awake]) < spec.linear_m_s ** 2)
                 & (np.einsum("ij,ij->i", states.angular[awake], states.angular[awake]) < spec.angular_rad_s ** 2))
        if pushed:
            still &= ~np.isin(awake, np.fromiter(pushed, dtype=np.int64))
        self._quiet_s[awake] = np.where(still, self._quiet_s[awake] + self._timestep, 0.0)
        ready = awake[self._quiet_s[awake] >= spec.after_s]
        if ready.size == 0:
            return
        # Finding islands costs a broadphase query per member: look every SLEEP_CHECK_PERIOD_S only
        # (a still island falls asleep up to that much later).
        if self._steps_to_sleep_check > 0:
            self._steps_to_sleep_check -= 1
            return
        self._steps_to_sleep_check = max(0, int(round(SLEEP_CHECK_PERIOD_S / self._timestep)) - 1)
        done: set[int] = set()
        for i in ready.tolist():
            if i in done:
                continue
            island = self._island(i)
            done.update(island)
            if all(self._quiet_s[j] >= spec.after_s for j in island):
                for j in island:
                    states.linear[j] = 0.0
                    states.angular[j] = 0.0
                    body_id = self.bodies[j].body_id
                    pybullet.resetBaseVelocity(body_id, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.client)
                    pybullet.changeDynamics(body_id, -1, activationState=pybullet.ACTIVATION_STATE_SLEEP,
                                            physicsClientId=self.client)
                    self._asleep[j] = True
        self._awake_changed()

    def _records_to_project(self) -> tuple[list[JointRecord], np.ndarray]:
        """The joints with an awake moving part, and those parts (all joints without sleeping)."""
        if self._awake_records is None:
            records = [r for r in self._joints.values()
                       if not self._sleep.enabled or any(i is not None and not self._asleep[i] and not self.bodies[i].fixed
                                                         for i in (r.parent_index, r.child_index))]
            jointed = {i for r in records for i in (r.parent_index, r.child_index) if i is not None and not self.bodies[i].fixed}
            self._awake_records = records
            self._awake_jointed = np.array(sorted(jointed), dtype=np.int64)
        if self._awake_jointed is None:  # found with the records, cleared with them
            raise RuntimeError("the awake joints' parts were not found with the awake joints")
        return self._awake_records, self._awake_jointed

    # --- pairs: collision filters and surface values ---------------------------------------------
    def _init_pairs(self, pair_filtering: bool | None) -> None:
        spec = self.scene.spec
        self._filter_reasons: dict[tuple[int, int], set[str]] = {}
        self._reach_filtering = (spec.sleeping.enabled or bool(spec.contact_pairs)) if pair_filtering is None else pair_filtering
        self._reach_separated: dict[tuple[int, int], tuple[object, object, bool]] = {}
        self._hulls: dict[int, np.ndarray] = {}
        n = len(self.bodies)
        ground = self.scene.spec.ground
        # per body (and the ground, last) the values set on it, its own first
        self._own_friction = np.array([{0: 0.0, 1: INFINITE_FRICTION, 2: part.spec.friction}[part.spec.friction_model]
                                       for part in self.scene.parts] + [ground.friction])
        self._own_restitution = np.array([part.spec.restitution for part in self.scene.parts] + [ground.restitution])
        self._applied_friction = self._own_friction.copy()
        self._applied_restitution = self._own_restitution.copy()
        self._friction_targets: dict[tuple[int, int], float] = {}
        self._restitution_targets: dict[tuple[int, int], float] = {}
        self._pair_models: dict[frozenset, int] = {}
        self._near: frozenset | None = None

        def node(name: str) -> int:
            return n if name == WORLD else self._index[name]

        for pair in spec.contact_pairs:
            key = (min(node(pair.a), node(pair.b)), max(node(pair.a), node(pair.b)))
            if not pair.collide:
                ids = [self.ground_id if name == WORLD else self.bodies[self._index[name]].body_id for name in (pair.a, pair.b)]
                if min(ids) >= 0:
                    self._filter_pair(ids[0], ids[1], "scene", True)
                continue
            if pair.friction_model is not None:
                self._pair_models[frozenset((pair.a, pair.b))] = pair.friction_model
                self._friction_targets[key] = friction_target(pair.friction_model, pair.friction or 0.0)
            if pair.restitution is not None:
                self._restitution_targets[key] = pair.restitution
        self._pair_targets = bool(self._friction_targets or self._restitution_targets)
        self._pair_bodies = sorted({i for pair in (*self._friction_targets, *self._restitution_targets) for i in pair})

    def _filter_pair(self, id_a: int, id_b: int, reason: str, filtered: bool) -> None:
        """Switch a pair's collision check off while any reason (a joint, the reaches, the scene) holds."""
        key = (min(id_a, id_b), max(id_a, id_b))
        reasons = self._filter_reasons.setdefault(key, set())
        before = bool(reasons)
        if filtered:
            reasons.add(reason)
        else:
            reasons.discard(reason)
        if bool(reasons) != before or reason == "joint":  # a joint's call as it always was: not conditional
            pybullet.setCollisionFilterPair(id_a, id_b, -1, -1, int(not reasons), physicsClientId=self.client)
        # Bullet's closest-point queries do not read the filter: the interference check keeps its own.
        pair = frozenset((id_a, id_b))
        if bool(reasons) != (pair in self._filtered_pairs):
            (self._filtered_pairs.add if reasons else self._filtered_pairs.discard)(pair)
            self._depth_cache = {}

    @property
    def filtered_pairs(self) -> dict[tuple[str, str], tuple[str, ...]]:
        """The part pairs not collision-checked, with why (joint, reach, scene)."""
        names = {body.body_id: body.name for body in self.bodies}
        names[self.ground_id] = WORLD
        return {(names[a], names[b]): tuple(sorted(r)) for (a, b), r in self._filter_reasons.items() if r}

    def _hull_world(self, i: int) -> np.ndarray:
        if i not in self._hulls:
            self._hulls[i] = np.asarray(self.scene.parts[i].mesh.convex_hull.vertices, dtype=float)
        pose = self.part2world(self._names[i])
        return self._hulls[i] @ pose[:3, :3].T + pose[:3, 3]

    def _reach(self, i: int) -> tuple[object, Reach] | None:
        """Where part i can ever be, with a key that changes when that does (None: anywhere)."""
        if self.bodies[i].fixed:
            return ("fixed",), Reach(self._hull_world(i))
        for name, record in self._joints.items():
            joint = record.joint
            if (record.child_index != i or joint.type not in REACH_JOINTS
                    or not (record.parent_index is None or self.bodies[record.parent_index].fixed)):
                continue
            hull = self._hull_world(i)
            parent_anchor, _ = joint_anchor_poses(record, self._states)
            axis, origin = parent_anchor[:3, 2], parent_anchor[:3, 3]
            # the reach depends on the joint's type, stroke and anchors, not on where along it the part is
            key = (name, joint.type, joint.translation_range_m, parent_anchor.tobytes(), record.anchor2child.tobytes())
            if joint.type == "fixed":
                return key, Reach(hull)
            if joint.type == "spherical":
                return key, Reach.ball(origin, float(np.max(np.linalg.norm(hull - origin, axis=1))))
            low, high = -np.inf, np.inf
            if joint.translation_range_m is not None:
                now = self.joint_coordinates(name).get("translation_m", 0.0)
                low, high = joint.translation_range_m[0] - now, joint.translation_range_m[1] - now
            com = self._states.positions[i]
            foot = origin + ((com - origin) @ axis) * axis
            radius = float(np.max(np.linalg.norm(hull - foot, axis=1)))
            if joint.type == "prismatic":
                return key, Reach(hull, axis, low, high)
            if joint.type == "revolute":
                return key, Reach.ball(foot, radius)
            return key, Reach(Reach.ball(foot, radius).points_m, axis, low, high)  # cylindrical
        return None

    def _update_reach_filters(self) -> None:
        """Filter the pairs whose reaches never meet; re-enable those that may meet after a joint change."""
        if not self._reach_filtering:
            return
        reaches = {i: r for i in range(len(self.bodies)) if (r := self._reach(i)) is not None}
        indices = sorted(reaches)
        for k, i in enumerate(indices):
            for j in indices[k + 1:]:
                if self.bodies[i].fixed and self.bodies[j].fixed:
                    continue  # Bullet never pairs two static bodies (broadphase filter groups)
                (key_i, reach_i), (key_j, reach_j) = reaches[i], reaches[j]
                cached = self._reach_separated.get((i, j))
                if cached is not None and cached[0] == key_i and cached[1] == key_j:
                    continue
                separated = not can_touch(reach_i, reach_j, REACH_MARGIN_M)
                self._reach_separated[i, j] = (key_i, key_j, separated)
                self._filter_pair(self.bodies[i].body_id, self.bodies[j].body_id, "reach", separated)
        for (i, j), (_, _, separated) in list(self._reach_separated.items()):
            if separated and (i not in reaches or j not in reaches):
                del self._reach_separated[i, j]
                self._filter_pair(self.bodies[i].body_id, self.bodies[j].body_id, "reach", False)

    def _apply_pair_surfaces(self) -> None:
        """Set the bodies' friction and restitution so that the near pairs combine to their pair values."""
        n = len(self.bodies)
        node = {body.body_id: i for i, body in enumerate(self.bodies)}
        node[self.ground_id] = n
        pairs = {(node[p[1]], node[p[2]]) for p in pybullet.getContactPoints(physicsClientId=self.client)
                 if p[1] in node and p[2] in node}
        # A contact's values are taken when it is made: the overridden parts' broadphase neighbours
        # count as near already, so that the step of an impact has its pair's restitution.
        for i in self._pair_bodies:
            if i == n:
                continue
            pairs.update((i, node[body_id]) for body_id in self._broadphase_neighbours(i) if body_id in node)
        near = frozenset((min(a, b), max(a, b)) for a, b in pairs if a != b)
        if near == self._near:
            return
        self._near = near
        friction = solve_values(self._own_friction, near, self._friction_targets)
        restitution = solve_values(self._own_restitution, near, self._restitution_targets)
        for k in np.flatnonzero((friction != self._applied_friction) | (restitution != self._applied_restitution)).tolist():
            body_id = self.ground_id if k == n else self.bodies[k].body_id
            pybullet.changeDynamics(body_id, -1, lateralFriction=float(friction[k]), restitution=float(restitution[k]),
                                    physicsClientId=self.client)
        self._applied_friction, self._applied_restitution = friction, restitution

    def pair_surface(self, part_a: str, part_b: str) -> tuple[int, float, float]:
        """The friction model, the friction coefficient and the restitution Bullet applies between two parts now."""
        model_a, mu_a, restitution_a = self._surface_of(part_a)
        model_b, mu_b, restitution_b = self._surface_of(part_b)
        model, mu = combine_friction(model_a, mu_a, model_b, mu_b)
        if not self._pair_targets:
            return model, mu, restitution_a * restitution_b
        model = self._pair_models.get(frozenset((part_a, part_b)), model)
        n = len(self.bodies)
        a, b = (n if p == WORLD else self._index[p] for p in (part_a, part_b))
        applied = applied_friction(self._applied_friction[a], self._applied_friction[b])
        coefficient = {0: 0.0, 1: float("inf")}.get(model, applied)
        return model, coefficient, float(self._applied_restitution[a] * self._applied_restitution[b])

    # --- contacts ----------------------------------------------------------------------------
    def _mesh_features(self, name: str) -> MeshFeatures:
        if name not in self._features:
            if name == WORLD:
                self._features[name] = MeshFeatures.plane(self.scene.spec.ground.height_m)
            else:
                mesh = self.scene.part(name).mesh
                self._features[name] = MeshFeatures.from_mesh(mesh.vertices, mesh.faces)
        return self._features[name]

    def _name_of(self, body_id: int) -> str | None:
        if body_id == self.ground_id:
            return WORLD
        return self._by_id.get(body_id)

    def contacts(self, refresh: bool = False) -> ContactSet:
        """Contact records, classified against the meshes, with stable ids.

        PyBullet reports the contacts found during the last step; ``refresh`` runs the collision
        detection on the current poses first (after ``set_state``, or before any step).
        """
        if refresh:
            pybullet.performCollisionDetection(physicsClientId=self.client)
        found, keys = [], []
        parts_in_contact = set()
        frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # each part's frame and its inverse, once per call

        def frame(name: str) -> tuple[np.ndarray, np.ndarray]:
            if name not in frames:
                pose = np.eye(4) if name == WORLD else self.part2world(name)
                frames[name] = (pose, np.linalg.inv(pose))
            return frames[name]

        for point in pybullet.getContactPoints(physicsClientId=self.client):
            name_a, name_b = self._name_of(point[1]), self._name_of(point[2])
            distance = point[8]
            if name_a is None or name_b is None or distance > self.contact_tolerance_m:
                continue
            (a2world, world2a), (b2world, world2b) = frame(name_a), frame(name_b)
            tolerance = self._classification_tolerance(name_a, name_b)
            result = classify_contact(point[5], point[6], point[7], self._mesh_features(name_a), a2world,
                                      self._mesh_features(name_b), b2world, tolerance, world2a, world2b)
            master, slave = (name_a, name_b) if result.master == "a" else (name_b, name_a)
            key = (master, slave, result.type, result.master_feature, result.slave_feature, result.exact)
            found.append((result, master, slave, distance, point[9]))
            keys.append(key)
            parts_in_contact.update({name_a, name_b})
        ids, added, removed = self._tracker.update(keys)
        self._contact_parts = frozenset(parts_in_contact - {WORLD})
        records = []
        seen = set()
        for contact_id, (result, master, slave, distance, force) in zip(ids, found):
            if contact_id in seen:
                continue  # the same feature pair reported twice (several manifold points)
            seen.add(contact_id)
            records.append(self._record(contact_id, result, master, slave, distance, force))
        return ContactSet(tuple(records), frozenset(added), frozenset(removed))

    def _classification_tolerance(self, name_a: str, name_b: str) -> float:
        sizes = [self.bodies[self._index[n]].size_m for n in (name_a, name_b) if n != WORLD]
        return float(min(1e-3, 0.02 * min(sizes))) if sizes else 1e-3

    def _surface_of(self, name: str) -> tuple[int, float, float]:
        if name == WORLD:
            ground = self.scene.spec.ground
            return 2, ground.friction, ground.restitution
        return self._surface[name]

    def _record(self, contact_id, result, master, slave, distance, force) -> ContactRecord:
        model, mu, restitution = self.pair_surface(master, slave)
        return ContactRecord(contact_id, master, slave, result.type, result.position_m, result.edge_master,
                             result.edge_slave, result.normal, restitution, model, mu,
                             float(distance), float(force), result.exact)


__all__: Sequence[str] = ("BulletEngine",)
