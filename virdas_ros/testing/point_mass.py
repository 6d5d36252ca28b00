"""Reference rigid body for testing the stiffness controller: semi-implicit Euler, optional prismatic slide."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError, PhysicsError
from virdas_ros.core.geometry import Pose, as_vector3
from virdas_ros.core.stiffness import as_positive


@dataclass(frozen=True)
class PrismaticSlide:
    """A prismatic joint to the world along ``axis_world`` (3,) through the body's start position.

    The body translates only along the axis and does not rotate. Resistances along the
    axis: a spring load ``-load_stiffness_n_per_m * s`` (s the stroke from the start, m) and
    Coulomb friction of magnitude ``friction_coefficient * mass * gravity`` (N).
    """

    axis_world: np.ndarray
    load_stiffness_n_per_m: float = 0.0
    friction_coefficient: float = 0.0
    gravity_m_per_s2: float = 9.81


class RigidBodySim:
    """A rigid body with isotropic inertia stepped by semi-implicit (symplectic) Euler, like PyBullet.

    Isotropic inertia (a scalar, kg m^2) has no gyroscopic term, so ``I dw/dt = tau``.
    ``substeps`` > 1 holds the wrench over ``substeps`` equal sub-steps of one call
    (a controller running slower than the physics, zero-order hold).
    """

    def __init__(self, mass_kg: float, inertia_kg_m2: float, start: Pose, slide: PrismaticSlide | None = None) -> None:
        self.mass_kg = as_positive(mass_kg, "mass_kg")
        self.inertia_kg_m2 = as_positive(inertia_kg_m2, "inertia_kg_m2")
        self.position_m: np.ndarray = np.array(start.position_m, dtype=float)
        self.rotation = Rotation.from_quat(start.quat_xyzw)
        self.velocity_m_per_s: np.ndarray = np.zeros(3)
        self.angular_velocity_rad_per_s: np.ndarray = np.zeros(3)
        self.slide = slide
        self._start_m = self.position_m.copy()
        if slide is not None:
            axis = as_vector3(slide.axis_world, "slide axis_world")
            norm = float(np.linalg.norm(axis))
            if norm == 0.0:
                raise InputError("slide axis_world must be non-zero")
            self._axis = axis / norm

    @property
    def pose(self) -> Pose:
        """Current pose of the body's centre of mass."""
        return Pose(self.position_m.copy(), self.rotation.as_quat())

    @property
    def twist(self) -> np.ndarray:
        """(6,) angular (rad/s) then linear (m/s) velocity, world frame (geometry.TWIST_ORDER)."""
        return np.concatenate([self.angular_velocity_rad_per_s, self.velocity_m_per_s])

    def kinetic_energy_j(self) -> float:
        """Kinetic energy (J)."""
        return 0.5 * self.mass_kg * float(self.velocity_m_per_s @ self.velocity_m_per_s) + 0.5 * self.inertia_kg_m2 * float(
            self.angular_velocity_rad_per_s @ self.angular_velocity_rad_per_s)

    def step(self, force_world_n: np.ndarray, torque_world_nm: np.ndarray, timestep_s: float, substeps: int = 1) -> None:
        """Advance by ``timestep_s`` under a wrench (3,) N and (3,) N m at the centre of mass, held constant."""
        force = np.asarray(force_world_n, dtype=float)
        torque = np.asarray(torque_world_nm, dtype=float)
        if not (np.all(np.isfinite(force)) and np.all(np.isfinite(torque))):
            raise PhysicsError(f"non-finite wrench: force {force.tolist()}, torque {torque.tolist()}")
        h = timestep_s / substeps
        for _ in range(substeps):
            if self.slide is None:
                self.velocity_m_per_s = self.velocity_m_per_s + h * force / self.mass_kg
                self.position_m = self.position_m + h * self.velocity_m_per_s
                self.angular_velocity_rad_per_s = self.angular_velocity_rad_per_s + h * torque / self.inertia_kg_m2
                self.rotation = Rotation.from_rotvec(h * self.angular_velocity_rad_per_s) * self.rotation
            else:
                self._slide_step(force, h)
        if not (np.all(np.isfinite(self.position_m)) and np.all(np.isfinite(self.velocity_m_per_s))):
            raise PhysicsError("the body's state became non-finite")

    def _slide_step(self, force: np.ndarray, h: float) -> None:
        slide = self.slide
        assert slide is not None
        stroke_m = float((self.position_m - self._start_m) @ self._axis)
        speed = float(self.velocity_m_per_s @ self._axis)
        axial_n = float(force @ self._axis) - slide.load_stiffness_n_per_m * stroke_m
        speed += h * axial_n / self.mass_kg
        friction_dv = h * slide.friction_coefficient * slide.gravity_m_per_s2
        # Coulomb friction as an impulse that can stop the body but never reverse it.
        speed = math.copysign(max(abs(speed) - friction_dv, 0.0), speed)
        stroke_m += h * speed
        self.velocity_m_per_s = speed * self._axis
        self.position_m = self._start_m + stroke_m * self._axis
        self.angular_velocity_rad_per_s = np.zeros(3)
