"""The scene's ``sleeping:`` and ``contact_pairs:`` sections: parsed values and one-line errors naming the culprit."""

from __future__ import annotations

import pytest

from virdas_ros.core.errors import SceneError
from virdas_ros.core.scene import ContactPairSpec, SleepSpec, parse_scene


def scene(**top):
    parts = [{"name": "a", "mesh": "a.obj", "mass_kg": 1.0}, {"name": "b", "mesh": "b.obj", "mass_kg": 1.0}]
    return parse_scene({"parts": parts, **top}, source="s.yaml")


def test_sleeping_is_off_unless_asked_for_and_takes_its_thresholds():
    assert scene().sleeping == SleepSpec(enabled=False)
    assert scene(sleeping=True).sleeping == SleepSpec(enabled=True)
    spec = scene(sleeping={"linear_m_s": 0.01, "angular_rad_s": 0.1, "after_s": 1.0}).sleeping
    assert spec == SleepSpec(True, 0.01, 0.1, 1.0)
    assert scene(sleeping={"enabled": False}).sleeping.enabled is False


@pytest.mark.parametrize("value, message", [
    ({"after_s": 0}, r"s\.yaml: sleeping after_s: expected a positive number, got 0"),
    ({"enabled": "yes"}, r"sleeping enabled: expected true or false, got 'yes'"),
    ({"quiet": 1}, r"sleeping: unknown key 'quiet'"),
    ([1], r"sleeping: expected a mapping, got a list"),
])
def test_bad_sleeping_sections_are_refused(value, message):
    with pytest.raises(SceneError, match=message):
        scene(sleeping=value)


def test_contact_pairs_parse_with_names_or_numbers_for_the_model():
    pairs = scene(contact_pairs=[
        {"a": "a", "b": "b", "friction_model": "coulomb", "friction": 0.2, "restitution": 0.3},
        {"a": "a", "b": "world", "friction_model": 0},
        {"a": "world", "b": "b", "friction": 0.7},
    ]).contact_pairs
    assert pairs[0] == ContactPairSpec("a", "b", 2, 0.2, 0.3, True)
    assert pairs[1] == ContactPairSpec("a", "world", 0, None, None, True)
    assert pairs[2] == ContactPairSpec("world", "b", 2, 0.7, None, True)  # a coefficient alone: Coulomb
    assert scene(contact_pairs=[{"a": "b", "b": "world", "collide": False}]).contact_pairs[0].collide is False


@pytest.mark.parametrize("pair, message", [
    ({"a": "a", "b": "c", "friction": 0.1},
     r"s\.yaml: contact_pairs\[0\]: unknown part b: 'c'; parts are a, b \(or 'world'\)"),
    ({"a": "a", "b": "b", "friction_model": 3},
     r"contact_pairs\[0\] friction_model: expected one of none, infinite, coulomb \(or 0, 1, 2\), got 3"),
    ({"a": "a", "b": "b", "friction_model": "sticky"}, r"friction_model: expected one of .* got 'sticky'"),
    ({"a": "a", "b": "b", "friction_model": "none", "friction": 0.3},
     r"a friction coefficient is for the coulomb model only, not none"),
    ({"a": "a", "b": "b", "friction_model": "coulomb"}, r"the coulomb model needs a friction coefficient"),
    ({"a": "a", "b": "b", "restitution": 1.5}, r"contact_pairs\[0\] restitution: expected a number in \[0, 1\], got 1.5"),
    ({"a": "a", "b": "b", "friction": -1}, r"friction: expected a number >= 0"),
    ({"a": "a", "b": "a", "friction": 0.1}, r"a and b are both 'a'"),
    ({"a": "a", "b": "b"}, r"give friction_model, friction, restitution or collide: false"),
    ({"a": "a", "b": "b", "mu": 0.1}, r"contact_pairs\[0\]: unknown key 'mu'"),
    ({"a": "a", "b": "b", "collide": "no"}, r"collide: expected true or false"),
])
def test_bad_contact_pairs_are_refused_with_the_reason(pair, message):
    with pytest.raises(SceneError, match=message):
        scene(contact_pairs=[pair])


def test_a_pair_given_twice_is_refused():
    with pytest.raises(SceneError, match=r"contact_pairs\[1\]: the pair 'b', 'a' is given twice \(also contact_pairs\[0\]\)"):
        scene(contact_pairs=[{"a": "a", "b": "b", "friction": 0.1}, {"a": "b", "b": "a", "restitution": 0.1}])
    with pytest.raises(SceneError, match=r"contact_pairs: expected a list of pairs, got a mapping"):
        scene(contact_pairs={"a": "a"})
