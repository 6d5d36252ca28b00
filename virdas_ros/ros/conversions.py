"""Conversions between geometry_msgs messages and numpy arrays (metres, xyzw quaternions)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Twist, Vector3, Wrench

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import QUATERNION_NORM_TOLERANCE, as_unit_quaternion, as_vector3
from virdas_ros.core.joint_motion import JointGeometry


def point_to_array(point: Point | Vector3) -> np.ndarray:
    return np.array([point.x, point.y, point.z], dtype=float)


def array_to_point(values) -> Point:
    x, y, z = (float(v) for v in values)
    return Point(x=x, y=y, z=z)


def array_to_vector3(values) -> Vector3:
    x, y, z = (float(v) for v in values)
    return Vector3(x=x, y=y, z=z)


def quaternion_to_array(quaternion: Quaternion) -> np.ndarray:
    return np.array([quaternion.x, quaternion.y, quaternion.z, quaternion.w], dtype=float)


def array_to_quaternion(values_xyzw) -> Quaternion:
    x, y, z, w = (float(v) for v in values_xyzw)
    return Quaternion(x=x, y=y, z=z, w=w)


def pose_to_arrays(pose: Pose, what: str = "pose") -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) [m] and unit quaternion (4,) xyzw of a Pose, validated by geometry's rules.

    Raises:
        InputError: a non-finite value, or a quaternion whose norm is not within
            geometry.QUATERNION_NORM_TOLERANCE of 1 (a small deviation is normalised).
    """
    return (as_vector3(point_to_array(pose.position), f"{what} position"),
            as_unit_quaternion(quaternion_to_array(pose.orientation), f"{what} orientation"))


def arrays_to_pose(position_m, quaternion_xyzw) -> Pose:
    return Pose(position=array_to_point(position_m), orientation=array_to_quaternion(quaternion_xyzw))


def arrays_to_twist(linear_m_per_s, angular_rad_per_s) -> Twist:
    return Twist(linear=array_to_vector3(linear_m_per_s), angular=array_to_vector3(angular_rad_per_s))


def twist_to_arrays(twist: Twist) -> tuple[np.ndarray, np.ndarray]:
    return point_to_array(twist.linear), point_to_array(twist.angular)


def arrays_to_wrench(force_n, torque_nm) -> Wrench:
    return Wrench(force=array_to_vector3(force_n), torque=array_to_vector3(torque_nm))


def wrench_to_arrays(wrench: Wrench, what: str = "wrench") -> tuple[np.ndarray, np.ndarray]:
    force_n = point_to_array(wrench.force)
    torque_nm = point_to_array(wrench.torque)
    if not (np.all(np.isfinite(force_n)) and np.all(np.isfinite(torque_nm))):
        raise InputError(f"{what}: non-finite force {force_n.tolist()} or torque {torque_nm.tolist()}")
    return force_n, torque_nm


def time_to_seconds(stamp: Time) -> float:
    """Seconds of a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9


def time_to_ns(stamp) -> int:
    """Nanoseconds of a builtin_interfaces/Time (or of anything with ``sec`` and ``nanosec``), exact."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds_to_time(time_s: float) -> Time:
    """A builtin_interfaces/Time from seconds, rounded to the nanosecond."""
    total_ns = int(round(time_s * 1e9))
    return Time(sec=total_ns // 1_000_000_000, nanosec=total_ns % 1_000_000_000)


def pose_matrix(pose: Pose) -> np.ndarray | None:
    """(4, 4) of a geometry_msgs/Pose; None for an unset (zero), non-finite or non-unit one (the
    project's one tolerance, ``QUATERNION_NORM_TOLERANCE``)."""
    quaternion = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
    position = point_to_array(pose.position)
    norm = float(np.linalg.norm(quaternion))
    if not (np.all(np.isfinite(position)) and np.isfinite(norm) and abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE):
        return None
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat(quaternion / norm).as_matrix()
    matrix[:3, 3] = position
    return matrix


def joint_geometry(spec) -> JointGeometry:
    """A virdas_msgs/JointSpec as the core's JointGeometry (its geometry in the parent's frame): the one
    conversion of a joint spec, for the physics and the stiffness controller alike."""
    return JointGeometry(spec.name, spec.type, spec.parent, spec.child,
                         point_to_array(spec.axis_point), point_to_array(spec.axis_direction),
                         point_to_array(spec.plane_point), point_to_array(spec.plane_normal),
                         point_to_array(spec.center),
                         translation_range_m=(spec.translation_lower_m, spec.translation_upper_m),
                         rotation_range_rad=(spec.rotation_lower_rad, spec.rotation_upper_rad),
                         child2parent=pose_matrix(spec.child2parent))
