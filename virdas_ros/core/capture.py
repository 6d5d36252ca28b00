"""Capture of declared assembly relations during assembly: capture, joint re-derivation, release.

A declared constraint becomes active (is *captured*) when its features come within the capture
tolerance; the joint of its part pair is then re-derived from the active constraints. An active
constraint is *released* when the parts are pulled free with more than the release force, or
when its features drift beyond the release tolerance (e.g. parts moved by hand in geometric
mode). A force-released constraint is not captured again until its features have first left
the capture tolerance, so that a part being pulled off does not snap straight back.

Typical use by a node::

    manager = CaptureManager.from_assembly(load_assembly("scene.yaml"))
    events = manager.update({"r1": r1_2scene, "r2": (position_m, quaternion_xyzw)},
                            forces_n={"r2": [0.0, 0.0, 12.0]})
    for pair, joint in manager.joints.items(): ...
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from virdas_ros.core.dof import (
    Constraint, JointResult, Residual, Tolerances, analyze_pair, group_pairs, residuals, validate_constraint,
)
from virdas_ros.core.errors import ConstraintError, InputError
from virdas_ros.core.features import Feature, SceneFeature, feature_reach_m
from virdas_ros.core.geometry import as_transform, as_vector3

EVENT_KINDS = ("captured", "released", "joint_formed", "joint_changed", "joint_removed", "redundant", "conflict")


@dataclass(frozen=True)
class CaptureSettings:
    """Capture and release thresholds.

    ``capture_distance_m`` / ``capture_angle_rad``: a constraint is captured when its residual is
    within both. ``release_force_n``: newtons of pull-off force that release it. The release
    tolerances (default: twice the capture ones) release a constraint whose features drift apart;
    they are also the tolerances of the joint analysis of active constraints.
    """

    capture_distance_m: float = 0.005
    capture_angle_rad: float = 0.05
    release_force_n: float = 5.0
    release_distance_m: float | None = None
    release_angle_rad: float | None = None

    def __post_init__(self) -> None:
        for name in ("capture_distance_m", "capture_angle_rad", "release_force_n", "release_distance_m", "release_angle_rad"):
            value = getattr(self, name)
            if value is not None and (not np.isfinite(value) or value <= 0):
                raise InputError(f"CaptureSettings.{name}: expected a positive number, got {value}")

    @property
    def release_tolerances(self) -> Tolerances:
        return Tolerances(
            distance_m=self.release_distance_m or 2.0 * self.capture_distance_m,
            angle_rad=self.release_angle_rad or 2.0 * self.capture_angle_rad,
        )  # consistency tolerances stay at their tight defaults


@dataclass(frozen=True)
class CaptureEvent:
    """Something that happened to a part pair during ``update``.

    ``kind``: one of EVENT_KINDS. ``constraints``: the names involved. ``joint``: the pair's joint
    after the event (None when it has none). ``message``: one readable line.
    """

    kind: str
    parent: str
    child: str
    constraints: tuple[str, ...]
    joint: str | None
    message: str


class CaptureManager:
    """Tracks which declared constraints are active and the joint of every part pair."""

    def __init__(self, features: Mapping[str, Feature], constraints: Sequence[Constraint],
                 settings: CaptureSettings = CaptureSettings()) -> None:
        """``features`` by name; ``constraints`` are validated here (ConstraintError on bad ones)."""
        self._features = dict(features)
        for constraint in constraints:
            validate_constraint(constraint, self._features)
        self._settings = settings
        self._pairs = group_pairs(list(constraints), self._features)
        self._pair_of = {c.name: pair for pair, group in self._pairs.items() for c in group}
        self._constraints = {c.name: c for c in constraints}
        self._parts = sorted({f.part for f in self._features.values()})
        self._part2scene = {part: np.eye(4) for part in self._parts}
        self._active: set[str] = set()
        self._disarmed: set[str] = set()
        self._joints: dict[tuple[str, str], JointResult] = {}

    @classmethod
    def from_assembly(cls, assembly, settings: CaptureSettings = CaptureSettings()) -> CaptureManager:
        """Build from a ``virdas_ros.core.assembly.Assembly``; its part poses are the initial ones."""
        manager = cls(assembly.features, list(assembly.constraints.values()), settings)
        manager._part2scene.update({p: pose for p, pose in assembly.part2scene.items() if p in manager._part2scene})
        return manager

    @property
    def active(self) -> frozenset[str]:
        """Names of the captured (active) constraints."""
        return frozenset(self._active)

    @property
    def joints(self) -> dict[tuple[str, str], JointResult]:
        """Current joint per (parent, child) pair that has at least one active constraint.

        Parameters are in the scene frame at the update that last re-derived the joint; use
        ``JointResult.child2parent`` and the parent's pose to carry them along.
        """
        return dict(self._joints)

    @property
    def constraints(self) -> dict[str, Constraint]:
        """The declared constraints by name."""
        return dict(self._constraints)

    @property
    def part2scene(self) -> dict[str, np.ndarray]:
        """The last pose (4, 4) [m] of every part that carries a feature."""
        return {part: pose.copy() for part, pose in self._part2scene.items()}

    def pair_of(self, constraint: Constraint) -> tuple[str, str]:
        """The (parent, child) pair ``constraint`` would belong to among the declared ones."""
        parts = {self._features[constraint.a].part, self._features[constraint.b].part}
        others = [c for c in self._constraints.values() if c.name != constraint.name]
        return next(pair for pair in group_pairs([*others, constraint], self._features) if set(pair) == parts)

    def trial(self, pair: tuple[str, str], constraints: Sequence[Constraint]) -> JointResult:
        """The joint ``constraints`` (validated, all on ``pair``) would give at the current poses (nothing changes)."""
        return analyze_pair(*pair, list(constraints), self._features, self._part2scene, self._settings.release_tolerances)

    def set_constraints(self, constraints: Sequence[Constraint]) -> list[CaptureEvent]:
        """Replace the declared constraints (validated first: ConstraintError and nothing changes).

        A kept constraint keeps its state (active, disarmed); a changed one (e.g. marked weak) stays
        captured if it was. The joints of the pairs touched are re-derived, then the relations whose
        features hold at the current poses are captured, as by ``update``.
        """
        for constraint in constraints:
            validate_constraint(constraint, self._features)
        names = [c.name for c in constraints]
        if len(set(names)) != len(names):
            raise ConstraintError(f"duplicate constraint names in {sorted(n for n in set(names) if names.count(n) > 1)}")
        old, new = self._constraints, {c.name: c for c in constraints}
        touched = {self._pair_of[n] for n in old if new.get(n) != old[n]}
        self._pairs = group_pairs(list(constraints), self._features)
        self._pair_of = {c.name: pair for pair, group in self._pairs.items() for c in group}
        self._constraints = new
        touched |= {self._pair_of[n] for n in new if old.get(n) != new[n]}
        self._active &= set(new)
        self._disarmed &= set(new)
        events = []
        for pair in sorted(touched | (set(self._joints) - set(self._pairs))):
            events += self._rederive(pair)
        return events + self.update({})

    def update(self, part2scene: Mapping[str, ArrayLike], forces_n: Mapping[str, ArrayLike] | None = None) -> list[CaptureEvent]:
        """Take new part poses and applied forces; return the events, in order.

        ``part2scene``: part name to a (4, 4) transform or ``(position_m (3,), quaternion_xyzw (4,))``
        in the scene frame; parts not given keep their last pose (initially identity or the
        assembly's). ``forces_n``: part name to the applied force (3,), newtons, scene frame.
        Unknown part names and malformed arrays raise InputError; nothing is changed then.
        """
        poses = self._checked_poses(part2scene)
        forces = self._checked_forces(forces_n or {})
        self._part2scene.update(poses)
        scene = {name: f.in_scene(self._part2scene[f.part]) for name, f in self._features.items()}
        now = residuals(list(self._constraints.values()), scene)
        changed: set[tuple[str, str]] = set()
        events = self._release(scene, now, forces, changed)
        events += self._capture(now, changed, scene)
        for pair in sorted(changed):
            events += self._rederive(pair)
        return events

    # -- input checks -----------------------------------------------------------------------

    def _checked_poses(self, part2scene: Mapping[str, ArrayLike]) -> dict[str, np.ndarray]:
        out = {}
        for part, pose in part2scene.items():
            self._known_part(part)
            out[part] = as_transform(pose, f"pose of part {part!r}")
        return out

    def _checked_forces(self, forces_n: Mapping[str, ArrayLike]) -> dict[str, np.ndarray]:
        out = {}
        for part, force in forces_n.items():
            self._known_part(part)
            out[part] = as_vector3(force, f"force on part {part!r} (N)")
        return out

    def _known_part(self, part: str) -> None:
        if part not in self._part2scene:
            raise InputError(f"unknown part {part!r}; known parts: {', '.join(self._parts)}")

    # -- release and capture ----------------------------------------------------------------

    def _release(self, scene, now, forces, changed) -> list[CaptureEvent]:
        events = []
        tolerances = self._settings.release_tolerances
        for name in sorted(self._active):
            constraint = self._constraints[name]
            pull_n = self._pull_off(constraint, scene, forces)
            if pull_n > self._settings.release_force_n:
                reason = f"pulled free with {pull_n:.3g} N > {self._settings.release_force_n:g} N"
                self._disarmed.add(name)
            elif not now[name].holds(tolerances):
                reason = f"features moved apart ({_describe(now[name])})"
            else:
                continue
            self._active.discard(name)
            changed.add(self._pair_of[name])
            events.append(self._event("released", name, f"constraint {name!r} released: {reason}"))
        return events

    def _capture(self, now, changed, scene) -> list[CaptureEvent]:
        events = []
        within = Tolerances(distance_m=self._settings.capture_distance_m, angle_rad=self._settings.capture_angle_rad)
        for name in sorted(set(self._constraints) - self._active):
            if not (now[name].holds(within) and self._within_reach(self._constraints[name], scene)):
                self._disarmed.discard(name)
                continue
            if name in self._disarmed:
                continue
            pair = self._pair_of[name]
            trial = self._analyze(pair, self._active | {name})
            conflicts = [f for f in trial.findings if f.kind == "conflict" and "cannot hold together" in f.message]
            if conflicts:
                self._disarmed.add(name)
                events.append(CaptureEvent("conflict", *pair, conflicts[0].constraints, self._joint_name(pair),
                                           f"constraint {name!r} not captured: {conflicts[0].message}"))
                continue
            self._active.add(name)
            changed.add(pair)
            events.append(self._event("captured", name, f"constraint {name!r} captured ({_describe(now[name])})"))
        return events

    def _within_reach(self, constraint: Constraint, scene: Mapping[str, SceneFeature]) -> bool:
        """True unless a feature with a capture radius is further away than that radius."""
        for this, other in ((constraint.a, constraint.b), (constraint.b, constraint.a)):
            radius_m = self._features[this].capture_radius_m
            if radius_m is not None and feature_reach_m(scene[this], scene[other]) > radius_m:
                return False
        return True

    def _pull_off(self, constraint: Constraint, scene: Mapping[str, SceneFeature], forces) -> float:
        """Force (N) pulling the features of ``constraint`` apart, from the parts' relative force."""
        fa, fb = scene[constraint.a], scene[constraint.b]
        relative = forces.get(fb.part, np.zeros(3)) - forces.get(fa.part, np.zeros(3))
        return pull_off_force(constraint.type, fa, fb, relative)

    # -- joints -----------------------------------------------------------------------------

    def _analyze(self, pair: tuple[str, str], names: set[str]) -> JointResult:
        group = [c for c in self._pairs[pair] if c.name in names]
        return analyze_pair(*pair, group, self._features, self._part2scene, self._settings.release_tolerances)

    def _rederive(self, pair: tuple[str, str]) -> list[CaptureEvent]:
        names = {c.name for c in self._pairs.get(pair, ()) if c.name in self._active}
        before = self._joints.get(pair)
        if not names:
            self._joints.pop(pair, None)
            if not before:
                return []
            return [CaptureEvent("joint_removed", *pair, (), None, f"{pair[0]} -> {pair[1]}: no active constraint, no joint")]
        result = self._analyze(pair, names)
        self._joints[pair] = result
        events = [CaptureEvent(f.kind, *pair, f.constraints, result.joint, f.message)
                  for f in result.findings if f.kind in ("redundant", "conflict")
                  and (before is None or f not in before.findings)]
        if before is None:
            kind = "joint_formed"
        elif (before.joint, before.dof) != (result.joint, result.dof):
            kind = "joint_changed"
        else:
            return events
        events.append(CaptureEvent(kind, *pair, result.strong, result.joint,
                                   f"{pair[0]} -> {pair[1]}: {result.joint} ({result.motion.rotation}, "
                                   f"{result.motion.translation}, {result.dof} DOF)"))
        return events

    def _joint_name(self, pair: tuple[str, str]) -> str | None:
        joint = self._joints.get(pair)
        return None if joint is None else joint.joint

    def _event(self, kind: str, name: str, message: str) -> CaptureEvent:
        pair = self._pair_of[name]
        return CaptureEvent(kind, *pair, (name,), self._joint_name(pair), message)


def pull_off_force(ctype: str, fa: SceneFeature, fb: SceneFeature, relative_force_n: np.ndarray) -> float:
    """Part of the force (N) on b's part relative to a's that pulls the features apart.

    mate: the component along a's outward normal (pushing into the face never releases);
    point_on_plane, line_on_plane: the component leaving the plane on the side of its normal;
    align: the component along the normal, either sign; insert, point_on_line: the component
    across the axis; coincident: the whole force; parallel: none (it resists only torque).
    """
    if ctype == "mate":
        return float(relative_force_n @ fa.direction)
    if ctype in ("point_on_plane", "line_on_plane"):
        plane = fa if fa.kind == "plane" else fb
        sign = 1.0 if plane is fa else -1.0
        return float(sign * relative_force_n @ plane.direction)
    if ctype == "align":
        return abs(float(relative_force_n @ fa.direction))
    if ctype in ("insert", "point_on_line"):
        axis = fa if fa.kind == "axis" else fb
        along = relative_force_n @ axis.direction
        return float(np.linalg.norm(relative_force_n - along * axis.direction))
    if ctype == "coincident":
        return float(np.linalg.norm(relative_force_n))
    if ctype == "parallel":
        return 0.0
    raise ConstraintError(f"unknown constraint type {ctype!r}")


def _describe(residual: Residual) -> str:
    return f"distance {residual.distance_m:.3g} m, angle {residual.angle_rad:.3g} rad"
