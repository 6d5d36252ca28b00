"""Joint design A, chains: each joint a multibody of light links with PyBullet's native prismatic,
revolute and spherical joints between two JOINT_FIXED user constraints (to the parent and to the
child), so that PyBullet's own solver holds it. Faster than the projection, but its joints drift
by millimetres under vigorous dragging (bench/report.md).
"""

from __future__ import annotations


import numpy as np
import pybullet
from scipy.spatial.transform import Rotation

from virdas_ros.core.joint_motion import (
    cross3, rotation_matrix,
)
from virdas_ros.physics.bodies import Body

from virdas_ros.physics.joints import BodyStates, ChainHandle, JointRecord, joint_anchor_poses


# Design A: link sequences (joint type, axis in the anchor frame) per joint type.
_X, _Y, _Z = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
CHAIN_LINKS: dict[str, list[tuple[int, list[float]]]] = {
    "fixed": [],
    "revolute": [(pybullet.JOINT_REVOLUTE, _Z)],
    "prismatic": [(pybullet.JOINT_PRISMATIC, _Z)],
    "cylindrical": [(pybullet.JOINT_PRISMATIC, _Z), (pybullet.JOINT_REVOLUTE, _Z)],
    "spherical": [(pybullet.JOINT_SPHERICAL, _Z)],
    "planar": [(pybullet.JOINT_PRISMATIC, _X), (pybullet.JOINT_PRISMATIC, _Y), (pybullet.JOINT_REVOLUTE, _Z)],
    "cylinder_plane": [(pybullet.JOINT_PRISMATIC, _X), (pybullet.JOINT_PRISMATIC, _Y),
                       (pybullet.JOINT_REVOLUTE, _Z), (pybullet.JOINT_REVOLUTE, _X)],
    "sphere_plane": [(pybullet.JOINT_PRISMATIC, _X), (pybullet.JOINT_PRISMATIC, _Y), (pybullet.JOINT_SPHERICAL, _Z)],
}
# Which link carries the translation and the rotation range (None: not supported by the chain).
CHAIN_RANGE_LINKS: dict[str, tuple[int | None, int | None]] = {
    "revolute": (None, 0), "prismatic": (0, None), "cylindrical": (0, 1), "cylinder_plane": (None, 3),
}


def _quaternion(rotation: np.ndarray) -> list[float]:
    return Rotation.from_matrix(rotation).as_quat().tolist()


def chain_coordinates(joint_type: str, parent_anchor: np.ndarray, child_anchor: np.ndarray) -> list:
    """Joint positions of the chain links that put the last link on the child's anchor frame."""
    rotation_p = parent_anchor[:3, :3]
    offset = rotation_p.T @ (child_anchor[:3, 3] - parent_anchor[:3, 3])
    relative = rotation_p.T @ child_anchor[:3, :3]
    yaw = float(np.arctan2(relative[1, 0], relative[0, 0]))
    if joint_type == "revolute":
        return [yaw]
    if joint_type == "prismatic":
        return [offset[2]]
    if joint_type == "cylindrical":
        return [offset[2], yaw]
    if joint_type == "spherical":
        return [_quaternion(relative)]
    if joint_type == "planar":
        return [offset[0], offset[1], yaw]
    if joint_type == "cylinder_plane":
        remainder = rotation_matrix(np.array([0.0, 0.0, -yaw])) @ relative
        return [offset[0], offset[1], yaw, float(np.arctan2(remainder[2, 1], remainder[1, 1]))]
    if joint_type == "sphere_plane":
        return [offset[0], offset[1], _quaternion(relative)]
    return []


class ChainBuilder:
    """Design A: builds, re-synchronizes and removes chain multibodies."""

    def __init__(self, client: int, link_mass_ratio: float = 0.02, max_force_n: float = 1e4):
        self.client = client
        self.link_mass_ratio = link_mass_ratio
        self.max_force_n = max_force_n

    def build(self, record: JointRecord, states: BodyStates, bodies: list[Body]) -> ChainHandle:
        client = self.client
        joint_type = record.joint.type
        parent_anchor, child_anchor = joint_anchor_poses(record, states)
        child = bodies[record.child_index]
        parent = bodies[record.parent_index] if record.parent_index is not None else None
        links = CHAIN_LINKS[joint_type]
        constraint_ids: list[int] = []
        if not links:  # fixed: one user constraint, no chain
            # PyBullet fixes to the world only as the child (-1): then the part is the "parent" side
            first, first_frame, second, second_frame = (
                (parent.body_id, record.anchor2parent, child.body_id, record.anchor2child) if parent is not None
                else (child.body_id, record.anchor2child, -1, record.anchor2parent))
            constraint = pybullet.createConstraint(
                first, -1, second, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                parentFramePosition=first_frame[:3, 3].tolist(), childFramePosition=second_frame[:3, 3].tolist(),
                parentFrameOrientation=_quaternion(first_frame[:3, :3]),
                childFrameOrientation=_quaternion(second_frame[:3, :3]), physicsClientId=client)
            pybullet.changeConstraint(constraint, maxForce=self.max_force_n, physicsClientId=client)
            return ChainHandle(-1, [constraint], [])
        mass = max(self.link_mass_ratio * child.mass_kg, 1e-6)
        size = max(child.size_m, 1e-3)
        inertia = [mass * size * size / 6.0] * 3
        dynamic_parent = parent is not None and not parent.fixed
        chain_id = pybullet.createMultiBody(
            baseMass=mass if dynamic_parent else 0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=-1,
            basePosition=parent_anchor[:3, 3].tolist(), baseOrientation=_quaternion(parent_anchor[:3, :3]),
            linkMasses=[mass] * len(links), linkCollisionShapeIndices=[-1] * len(links),
            linkVisualShapeIndices=[-1] * len(links), linkPositions=[[0, 0, 0]] * len(links),
            linkOrientations=[[0, 0, 0, 1]] * len(links), linkInertialFramePositions=[[0, 0, 0]] * len(links),
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * len(links), linkParentIndices=list(range(len(links))),
            linkJointTypes=[t for t, _ in links], linkJointAxis=[a for _, a in links], physicsClientId=client)
        for link in range(-1, len(links)):
            if link >= 0 or dynamic_parent:
                pybullet.changeDynamics(chain_id, link, localInertiaDiagonal=inertia, linearDamping=0.0,
                                        angularDamping=0.0, jointDamping=0.0, physicsClientId=client)
        for link, (link_type, _) in enumerate(links):
            if link_type == pybullet.JOINT_SPHERICAL:
                pybullet.setJointMotorControlMultiDof(chain_id, link, pybullet.POSITION_CONTROL, targetPosition=[0, 0, 0, 1],
                                                      targetVelocity=[0, 0, 0], positionGain=0, velocityGain=0,
                                                      force=[0, 0, 0], physicsClientId=client)
            else:
                pybullet.setJointMotorControl2(chain_id, link, pybullet.VELOCITY_CONTROL, force=0, physicsClientId=client)
        translation_link, rotation_link = CHAIN_RANGE_LINKS.get(joint_type, (None, None))
        for range_link, bounds in ((translation_link, record.joint.translation_range_m),
                                   (rotation_link, record.joint.rotation_range_rad)):
            if range_link is not None and bounds is not None:
                lower, upper = (float(np.clip(b, -1e6, 1e6)) for b in bounds)  # PyBullet needs finite limits
                pybullet.changeDynamics(chain_id, range_link, jointLowerLimit=lower, jointUpperLimit=upper,
                                        jointLimitForce=self.max_force_n, physicsClientId=client)
        if parent is not None and dynamic_parent:
            constraint_ids.append(pybullet.createConstraint(
                parent.body_id, -1, chain_id, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                parentFramePosition=record.anchor2parent[:3, 3].tolist(), childFramePosition=[0, 0, 0],
                parentFrameOrientation=_quaternion(record.anchor2parent[:3, :3]), physicsClientId=client))
        constraint_ids.append(pybullet.createConstraint(
            chain_id, len(links) - 1, child.body_id, -1, pybullet.JOINT_FIXED, [0, 0, 0],
            parentFramePosition=[0, 0, 0], childFramePosition=record.anchor2child[:3, 3].tolist(),
            childFrameOrientation=_quaternion(record.anchor2child[:3, :3]), physicsClientId=client))
        for constraint in constraint_ids:
            pybullet.changeConstraint(constraint, maxForce=self.max_force_n, physicsClientId=client)
        handle = ChainHandle(chain_id, constraint_ids, [t for t, _ in links])
        self.sync(record, handle, states)
        return handle

    def sync(self, record: JointRecord, handle: ChainHandle, states: BodyStates) -> None:
        """Put the chain's base and links on the current parent and child poses and velocities."""
        if handle.body_id < 0:
            return
        client = self.client
        parent_anchor, child_anchor = joint_anchor_poses(record, states)
        pybullet.resetBasePositionAndOrientation(handle.body_id, parent_anchor[:3, 3].tolist(),
                                                 _quaternion(parent_anchor[:3, :3]), physicsClientId=client)
        origin = child_anchor[:3, 3]
        if record.parent_index is not None:
            p = record.parent_index
            parent_omega = states.angular[p]
            parent_velocity_at_anchor = states.linear[p] + cross3(parent_omega, parent_anchor[:3, 3] - states.positions[p])
            pybullet.resetBaseVelocity(handle.body_id, parent_velocity_at_anchor.tolist(), parent_omega.tolist(),
                                       physicsClientId=client)
            parent_velocity_at_origin = states.linear[p] + cross3(parent_omega, origin - states.positions[p])
        else:
            parent_omega = np.zeros(3)
            parent_velocity_at_origin = np.zeros(3)
        c = record.child_index
        omega_rel = parent_anchor[:3, :3].T @ (states.angular[c] - parent_omega)
        velocity_rel = parent_anchor[:3, :3].T @ (states.linear[c] + cross3(states.angular[c], origin - states.positions[c])
                                                  - parent_velocity_at_origin)
        coordinates = chain_coordinates(record.joint.type, parent_anchor, child_anchor)
        for link, (link_type, value) in enumerate(zip(handle.link_types, coordinates)):
            if link_type == pybullet.JOINT_SPHERICAL:
                relative = Rotation.from_quat(value).as_matrix()
                pybullet.resetJointStateMultiDof(handle.body_id, link, targetValue=list(value),
                                                 targetVelocity=(relative.T @ omega_rel).tolist(), physicsClientId=client)
                continue
            axis = np.array(CHAIN_LINKS[record.joint.type][link][1])
            speed = float(axis @ (velocity_rel if link_type == pybullet.JOINT_PRISMATIC else omega_rel))
            pybullet.resetJointState(handle.body_id, link, targetValue=float(value), targetVelocity=speed,
                                     physicsClientId=client)

    def remove(self, handle: ChainHandle) -> None:
        for constraint in handle.constraint_ids:
            pybullet.removeConstraint(constraint, physicsClientId=self.client)
        if handle.body_id >= 0:
            pybullet.removeBody(handle.body_id, physicsClientId=self.client)
