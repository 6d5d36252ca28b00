"""Live relations: the scene's joint ranges on derived joints, and edits (add, remove, weak, strong) refused when bad."""

import copy
import math
from pathlib import Path

import pytest
import yaml

from virdas_ros.core.capture import CaptureSettings
from virdas_ros.core.relation_edits import EditRequest, load_live_relations

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "hinge_slider.yaml"
SETTINGS = CaptureSettings(capture_distance_m=0.001)


@pytest.fixture
def live():
    return load_live_relations(SCENE, SETTINGS)


def joint_table(live):
    return {f"{p}__{c}": (r.joint, r.strong, r.weak) for (p, c), r in live.capture.joints.items()}


def snapshot(live):
    """Everything an edit may change: relations, captured set, joints with their ranges."""
    ranges = {pair: live.ranges_of(result)[0] for pair, result in live.capture.joints.items()}
    return copy.deepcopy(live.constraints), live.capture.active, joint_table(live), ranges


def test_derived_joints_carry_the_scenes_declared_ranges(live):
    assert live.rejected == []
    joints = live.capture.joints
    door, door_problem = live.ranges_of(joints[("post", "door")])
    slider, slider_problem = live.ranges_of(joints[("rail", "slider")])
    assert door_problem is None and slider_problem is None
    assert door.rotation_rad == pytest.approx((-1.5708, 1.5708), abs=1e-4)
    assert door.translation_m == (-math.inf, math.inf)
    assert slider.translation_m == pytest.approx((-0.05, 0.05), abs=1e-9)
    assert slider.rotation_rad == (-math.inf, math.inf)


def test_relation_limits_narrow_the_declared_range_and_contradicting_ones_are_rejected(tmp_path):
    data = yaml.safe_load(SCENE.read_text())
    data["constraints"]["slider_guided"]["limits"] = {"translation": [-0.02, 0.08]}
    data["constraints"]["door_on_pin"]["limits"] = {"rotation": [2.0, 3.0]}  # beyond the hinge's +-90 degrees
    path = tmp_path / "limited.yaml"
    path.write_text(yaml.safe_dump(data))
    live = load_live_relations(path, SETTINGS)
    assert len(live.rejected) == 1
    assert live.rejected[0].startswith("constraint 'door_on_pin' rejected: joint 'post__door': rotation range")
    assert "does not overlap the scene's [-90, 90] deg" in live.rejected[0]
    assert "door_on_pin" not in live.constraints
    slider, problem = live.ranges_of(live.capture.joints[("rail", "slider")])
    assert problem is None
    assert slider.translation_m == pytest.approx((-0.02, 0.05), abs=1e-9)  # narrowed, never widened to 0.08


def test_weak_and_strong_re_derive_the_joint(live):
    outcome = live.edit(EditRequest("weak", name="door_on_shoulder"))
    assert outcome.accepted, outcome.reason
    assert joint_table(live)["post__door"] == ("cylindrical", ("door_on_pin",), ("door_on_shoulder",))
    assert [e.kind for e in outcome.events] == ["joint_changed"]
    ranges, _ = live.ranges_of(live.capture.joints[("post", "door")])
    assert ranges.rotation_rad == pytest.approx((-1.5708, 1.5708), abs=1e-4)  # still the hinge's range
    assert live.edit(EditRequest("weak", name="door_on_shoulder")).reason == "relation 'door_on_shoulder' is weak already"
    outcome = live.edit(EditRequest("strong", name="door_on_shoulder"))
    assert outcome.accepted
    assert joint_table(live)["post__door"] == ("revolute", ("door_on_pin", "door_on_shoulder"), ())


def test_remove_and_add_back(live):
    outcome = live.edit(EditRequest("remove", name="slider_guided"))
    assert outcome.accepted and outcome.reason == "relation 'slider_guided' removed"
    assert "slider_guided" not in live.constraints
    assert joint_table(live)["rail__slider"][0] == "planar"
    outcome = live.edit(EditRequest("add", name="slider_guided", type="mate", feature_a="rail_side",
                                    feature_b="slider_guide", part_a="rail", part_b="slider"))
    assert outcome.accepted, outcome.reason
    assert "slider_guided" in live.capture.active  # its features hold where the parts are: captured at once
    assert joint_table(live)["rail__slider"] == ("prismatic", ("slider_guided", "slider_on_rail"), ())
    ranges, _ = live.ranges_of(live.capture.joints[("rail", "slider")])
    assert ranges.translation_m == pytest.approx((-0.05, 0.05), abs=1e-9)


def test_an_added_relation_with_limits_narrows_the_range(live):
    outcome = live.edit(EditRequest("add", name="stop", type="mate", feature_a="rail_top", feature_b="slider_bottom",
                                    translation_range_m=(-0.02, 0.07)))
    assert outcome.accepted, outcome.reason
    ranges, _ = live.ranges_of(live.capture.joints[("rail", "slider")])
    assert ranges.translation_m == pytest.approx((-0.02, 0.05), abs=1e-9)


BAD_REQUESTS = {
    "unknown feature": (EditRequest("add", name="x", type="mate", feature_a="rail_top", feature_b="nope"),
                        "add 'x': unknown feature 'nope' (feature b)"),
    "unknown part": (EditRequest("add", name="x", type="mate", feature_a="rail_top", feature_b="slider_bottom",
                                 part_a="table"), "add 'x': unknown part 'table'"),
    "feature on another part": (EditRequest("add", name="x", type="mate", feature_a="rail_top",
                                            feature_b="slider_bottom", part_b="door"),
                                "feature 'slider_bottom' is on part 'slider', not 'door'"),
    "existing name": (EditRequest("add", name="slider_guided", type="mate", feature_a="rail_top",
                                  feature_b="slider_bottom"), "a relation named 'slider_guided' exists already"),
    "wrong feature kinds": (EditRequest("add", name="x", type="insert", feature_a="rail_top", feature_b="slider_bottom"),
                            "type 'insert' needs features"),
    "conflicting": (EditRequest("add", name="tilt", type="align", feature_a="rail_side", feature_b="slider_bottom"),
                    "relation 'tilt' conflicts with the pair's others: constraints"),
    "range beyond the scene's": (EditRequest("add", name="x", type="mate", feature_a="rail_top",
                                             feature_b="slider_bottom", translation_range_m=(0.06, 0.07)),
                                 "does not overlap the scene's [-50, 50] mm"),
    "malformed range": (EditRequest("add", name="x", type="mate", feature_a="rail_top", feature_b="slider_bottom",
                                    rotation_range_rad=(1.0,)), "rotation_range_rad must be two finite numbers"),
    "parent flipped": (EditRequest("add", name="a_first", type="mate", feature_a="slider_bottom", feature_b="rail_top"),
                       "would make 'slider' the parent of the pair where 'rail' is"),
    "remove unknown": (EditRequest("remove", name="nothing"), "unknown relation 'nothing'; relations: door_on_pin"),
    "weak unknown": (EditRequest("weak", name="nothing"), "unknown relation 'nothing'"),
    "strong unnamed": (EditRequest("strong"), "no relation named"),
    "unknown operation": (EditRequest("rename", name="slider_guided"), "unknown operation 'rename'"),
}


@pytest.mark.parametrize("case", sorted(BAD_REQUESTS))
def test_a_bad_request_is_refused_with_a_reason_and_changes_nothing(live, case):
    request, reason = BAD_REQUESTS[case]
    before = snapshot(live)
    outcome = live.edit(request)
    assert not outcome.accepted
    assert reason in outcome.reason, outcome.reason
    assert outcome.events == []
    assert snapshot(live) == before


def test_marking_strong_a_relation_that_conflicts_is_refused(live):
    assert live.edit(EditRequest("add", name="tilt", type="align", feature_a="rail_side", feature_b="slider_bottom",
                                 weak=True)).accepted  # a weak relation is a positioning aid: never a conflict
    before = snapshot(live)
    outcome = live.edit(EditRequest("strong", name="tilt"))
    assert not outcome.accepted and "cannot hold together" in outcome.reason
    assert snapshot(live) == before


def test_a_joint_derived_beyond_the_scenes_range_keeps_the_scenes_range_and_says_why(tmp_path):
    import numpy as np
    from scipy.spatial.transform import Rotation

    data = yaml.safe_load(SCENE.read_text())
    data["constraints"]["door_on_pin"]["limits"] = {"rotation": [-0.1, 0.1]}
    path = tmp_path / "limited.yaml"
    path.write_text(yaml.safe_dump(data))
    live = load_live_relations(path, SETTINGS)
    assert live.rejected == []
    # The door turned 100 degrees about the post's axis (past the hinge's 90), its relations still holding.
    turn = Rotation.from_euler("z", 100.0, degrees=True)
    axis_m = np.array([-0.08, 0.02, 0.04])
    door2scene = np.eye(4)
    door2scene[:3, :3] = turn.as_matrix()
    door2scene[:3, 3] = axis_m + turn.apply(np.array([-0.045, 0.02, 0.04]) - axis_m)
    assert live.capture.update({"door": door2scene}) == []
    assert live.edit(EditRequest("weak", name="door_on_shoulder")).accepted  # re-derived there
    ranges, problem = live.ranges_of(live.capture.joints[("post", "door")])
    # From 100 degrees, the hinge's [-90, 90] is [-190, -10]: the pin's +-0.1 rad cannot hold within it.
    assert ranges.rotation_rad == pytest.approx((-1.5708 - np.radians(100.0), 1.5708 - np.radians(100.0)), abs=1e-4)
    assert problem.startswith("joint 'post__door': rotation range [-5.73, 5.73] deg does not overlap the scene's [-190, -10] deg")
    assert problem.endswith("; the scene's rotation [-190, -10] deg, translation [-inf, inf] mm applies")
