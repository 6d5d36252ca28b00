"""The assembly relations of a live session: capture, joint ranges from the scene, and edits at runtime.

``LiveRelations`` is the constraint manager's state without ROS: the declared relations and
their capture (``CaptureManager``), the scene's declared joints, and the ranges every derived
joint carries (``ranges_of``: the scene's range in the joint's own zero, narrowed by the
relations' limits, never wider than the scene). ``edit`` applies one request (add, remove,
weak, strong, list); a request that names an unknown feature, part or relation, or that the DOF
analysis finds inconsistent, is refused with a reason and changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from virdas_ros.core.capture import CaptureEvent, CaptureManager, CaptureSettings
from virdas_ros.core.dof import Constraint, JointResult, Limits, group_pairs, validate_constraint
from virdas_ros.core.errors import ConstraintError, InputError
from virdas_ros.core.joint_ranges import (
    Declared, JointRanges, RangeConflict, declared_in_spec_zero, declared_joints, describe, merged,
    parse_declared_joints, relation_ranges,
)
from virdas_ros.core.relations import Relations, joint_in_parent_frame, load_relations, read_yaml_mapping

OPERATIONS = ("list", "add", "remove", "weak", "strong")


@dataclass(frozen=True)
class EditRequest:
    """One request. ``add`` reads every field (features by name, ranges optional, from where the
    joint is derived); ``remove``/``weak``/``strong`` read ``name``; ``list`` reads nothing.
    ``part_a``/``part_b``, when given, must own ``feature_a``/``feature_b``."""

    operation: str
    name: str = ""
    type: str = ""
    feature_a: str = ""
    feature_b: str = ""
    part_a: str = ""
    part_b: str = ""
    offset_m: float = 0.0
    weak: bool = False
    rotation_range_rad: tuple[float, ...] = ()
    translation_range_m: tuple[float, ...] = ()


@dataclass(frozen=True)
class EditOutcome:
    """``accepted`` and a one-line ``reason``; ``events``: what the edit did to capture and joints."""

    accepted: bool
    reason: str
    events: list[CaptureEvent] = field(default_factory=list)


class EditRefused(ConstraintError):
    """A request that cannot be applied; the message is the reason given back."""


class LiveRelations:
    """Declared relations, their capture and the joints' ranges, editable at runtime."""

    def __init__(self, relations: Relations, declared: Mapping[tuple[str, str], Declared],
                 settings: CaptureSettings = CaptureSettings()) -> None:
        self.features = dict(relations.features)
        self.declared = dict(declared)
        self.rejected = list(relations.rejected)
        constraints = dict(relations.constraints)
        self.capture = CaptureManager(self.features, [], settings)
        self.capture.update({p: pose for p, pose in relations.part2scene.items() if p in self.parts})
        # A relation whose limits contradict the scene's joint is left out, like any bad relation.
        kept: list[Constraint] = []
        for constraint in constraints.values():
            try:
                self._check_ranges(constraint, [*kept, constraint])
            except RangeConflict as error:
                self.rejected.append(f"constraint {constraint.name!r} rejected: {error}")
                continue
            kept.append(constraint)
        self.capture = CaptureManager(self.features, kept, settings)
        self.initial_events = self.capture.update({p: pose for p, pose in relations.part2scene.items() if p in self.parts})

    @property
    def parts(self) -> set[str]:
        """Parts that carry features (the only ones this state concerns)."""
        return {feature.part for feature in self.features.values()}

    @property
    def constraints(self) -> dict[str, Constraint]:
        return self.capture.constraints

    # -- ranges -------------------------------------------------------------------------------

    def ranges_of(self, result: JointResult) -> tuple[JointRanges, str | None]:
        """The ranges a derived joint carries, and a problem line when the relations' limits had to give way.

        The scene's declared range for the pair, moved to the joint's zero, bounds everything; the
        relations' limits narrow it. Limits that do not overlap it are dropped (the scene wins).
        """
        given = _limits_ranges(result.limits)
        declared = self._declared_for(result)
        if declared is None:
            return given, None
        try:
            return merged(declared, given, f"{result.parent}__{result.child}"), None
        except RangeConflict as error:
            return declared, f"{error}; the scene's {describe(declared)} applies"

    def _declared_for(self, result: JointResult) -> JointRanges | None:
        declared = self.declared.get((result.parent, result.child))
        if declared is None:
            return None
        axis = joint_in_parent_frame(result).axis_direction
        return declared_in_spec_zero(declared, result.joint, axis, result.child2parent)

    def _check_ranges(self, constraint: Constraint, group: Sequence[Constraint]) -> None:
        """RangeConflict if ``constraint``'s limits cannot hold within the scene's joint for its pair."""
        if constraint.limits is None or constraint.weak:
            return
        pair = self.capture.pair_of(constraint)
        if pair not in self.declared:
            return
        pair_group = [c for c in group if not c.weak and self.capture.pair_of(c) == pair]
        result = self.capture.trial(pair, pair_group)
        declared = self._declared_for(result)
        if declared is None:
            raise RuntimeError(f"the scene declares no joint {result.parent}__{result.child} for the pair {pair}")
        merged(declared, _limits_ranges(constraint.limits), f"{pair[0]}__{pair[1]}")

    # -- edits --------------------------------------------------------------------------------

    def edit(self, request: EditRequest) -> EditOutcome:
        """Apply ``request``; refused requests change nothing and say why."""
        try:
            if request.operation not in OPERATIONS:
                raise EditRefused(f"unknown operation {request.operation!r}; expected one of {', '.join(OPERATIONS)}")
            if request.operation == "list":
                return EditOutcome(True, f"{len(self.constraints)} relations, {len(self.capture.active)} captured")
            if request.operation == "add":
                constraint = self._new_constraint(request)
                wanted = [*self.constraints.values(), constraint]
                what = f"relation {constraint.name!r} added ({constraint.type} {constraint.a} -> {constraint.b}" \
                       f"{', weak' if constraint.weak else ''})"
            else:
                current = self._existing(request.name)
                if request.operation == "remove":
                    wanted = [c for c in self.constraints.values() if c.name != current.name]
                    constraint, what = None, f"relation {current.name!r} removed"
                else:
                    weak = request.operation == "weak"
                    if current.weak == weak:
                        return EditOutcome(True, f"relation {current.name!r} is {request.operation} already")
                    constraint = replace(current, weak=weak)
                    wanted = [constraint if c.name == current.name else c for c in self.constraints.values()]
                    what = f"relation {current.name!r} marked {request.operation}"
            if constraint is not None:
                self._check_consistent(constraint, wanted)
            self._check_parents(wanted, request.name)
            events = self.capture.set_constraints(wanted)
        except (EditRefused, ConstraintError, InputError) as error:
            return EditOutcome(False, str(error))
        return EditOutcome(True, what, events)

    def _existing(self, name: str) -> Constraint:
        if not name:
            raise EditRefused("no relation named: give the relation's name")
        if name not in self.constraints:
            known = ", ".join(sorted(self.constraints)) or "none"
            raise EditRefused(f"unknown relation {name!r}; relations: {known}")
        return self.constraints[name]

    def _new_constraint(self, request: EditRequest) -> Constraint:
        if not request.name:
            raise EditRefused("add: give the new relation a name")
        if request.name in self.constraints:
            raise EditRefused(f"add: a relation named {request.name!r} exists already")
        for role, feature_name, part in (("a", request.feature_a, request.part_a), ("b", request.feature_b, request.part_b)):
            if part and part not in self.parts:
                raise EditRefused(f"add {request.name!r}: unknown part {part!r}; parts with features: "
                                  f"{', '.join(sorted(self.parts))}")
            if feature_name not in self.features:
                on = sorted(f for f, feature in self.features.items() if not part or feature.part == part)
                raise EditRefused(f"add {request.name!r}: unknown feature {feature_name!r} (feature {role}); "
                                  f"features{' of ' + repr(part) if part else ''}: {', '.join(on) or 'none'}")
            if part and self.features[feature_name].part != part:
                raise EditRefused(f"add {request.name!r}: feature {feature_name!r} is on part "
                                  f"{self.features[feature_name].part!r}, not {part!r}")
        limits = None
        if request.rotation_range_rad or request.translation_range_m:
            limits = Limits(rotation_rad=_pair(request.rotation_range_rad, "rotation_range_rad", request.name),
                            translation_m=_pair(request.translation_range_m, "translation_range_m", request.name))
        if not math.isfinite(request.offset_m):
            raise EditRefused(f"add {request.name!r}: offset must be finite, got {request.offset_m}")
        return Constraint(request.name, request.type, request.feature_a, request.feature_b,
                          float(request.offset_m), bool(request.weak), limits)

    def _check_parents(self, wanted: Sequence[Constraint], name: str) -> None:
        """EditRefused if the edit would swap parent and child of a pair (its joint's name and frame would change)."""
        before = {frozenset(pair): pair for pair in group_pairs(list(self.constraints.values()), self.features)}
        for pair in group_pairs(list(wanted), self.features):
            old = before.get(frozenset(pair))
            if old is not None and old != pair:
                raise EditRefused(f"relation {name!r}: the edit would make {pair[0]!r} the parent of the pair where "
                                  f"{old[0]!r} is (the pair's parent owns feature a of its relation with the smallest "
                                  f"name); give feature a on {old[0]!r}, or a name after the pair's others")

    def _check_consistent(self, constraint: Constraint, wanted: Sequence[Constraint]) -> None:
        """EditRefused if the DOF analysis of ``constraint``'s pair with it finds the relations inconsistent."""
        validate_constraint(constraint, self.features)
        pair = self.capture.pair_of(constraint)
        if constraint.weak:
            return
        group = [c for c in wanted if not c.weak and self.capture.pair_of(c) == pair]
        result = self.capture.trial(pair, group)
        for finding in result.findings:
            if finding.kind == "empty_limits" or (finding.kind == "conflict" and "cannot hold together" in finding.message):
                raise EditRefused(f"relation {constraint.name!r} conflicts with the pair's others: {finding.message}")
        try:
            self._check_ranges(constraint, group)
        except RangeConflict as error:
            raise EditRefused(f"relation {constraint.name!r}: {error}") from None


def _pair(values: Sequence[float], what: str, name: str) -> tuple[float, float] | None:
    if not values:
        return None
    if len(values) != 2 or not all(math.isfinite(v) for v in values) or values[0] > values[1]:
        raise EditRefused(f"add {name!r}: {what} must be two finite numbers [min, max] with min <= max, got {list(values)}")
    return (float(values[0]), float(values[1]))


def _limits_ranges(limits: Limits | None) -> JointRanges:
    if limits is None:
        return JointRanges()
    return relation_ranges(limits.rotation_rad, limits.translation_m)


def feature_of(features, name: str) -> tuple[str, np.ndarray, np.ndarray]:
    """(kind, point (3,) [m], direction (3,)) of a feature in its part's frame; zero direction for a point."""
    feature = features[name]
    direction = np.zeros(3) if feature.direction_part is None else np.asarray(feature.direction_part, float)
    return feature.kind, np.asarray(feature.point_part, float), direction


def load_live_relations(path, settings: CaptureSettings = CaptureSettings()) -> LiveRelations:
    """LiveRelations of a scene or assembly file: its relations and the ranges of its ``joints:`` section.

    A malformed file raises SceneError; a bad relation or declared joint is left out and named
    in ``rejected``.
    """
    relations = load_relations(path)
    data = read_yaml_mapping(path)
    joints, rejected = parse_declared_joints(data.get("joints"), relations.part2scene, str(path))
    live = LiveRelations(relations, declared_joints(joints, relations.part2scene), settings)
    live.rejected[:0] = rejected
    return live
