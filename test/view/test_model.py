"""The view's plain-data helpers: newest-message slots, event lines, panels, joint glyphs, the virtual hand."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from virdas_ros.core.errors import InputError
from virdas_ros.core.geometry import pose_to_matrix
from virdas_ros.view.model import (
    EventList,
    EventQueue,
    NewestSlot,
    StiffnessView,
    VirtualHand,
    contact_segments,
    event_line,
    glove_positions_rad,
    highlight_rgb,
    joint_glyph,
    parts_markdown,
    stiffness_markdown,
    wxyz_to_xyzw,
    wxyz_z_to,
    xyzw_to_wxyz,
)


def test_a_slot_gives_the_newest_value_once():
    slot = NewestSlot()
    assert slot.take(0) == (0, None)
    slot.put("a")
    slot.put("b")
    version, value = slot.take(0)
    assert (version, value) == (2, "b")
    assert slot.take(version) == (2, None)


def test_a_slot_taken_from_another_thread_never_loses_the_last_put():
    slot, seen = NewestSlot(), []
    version = 0

    def writer():
        for k in range(10000):
            slot.put(k)

    thread = threading.Thread(target=writer)
    thread.start()
    while thread.is_alive():
        version, value = slot.take(version)
        if value is not None:
            seen.append(value)
    thread.join()
    version, value = slot.take(version)
    if value is not None:
        seen.append(value)
    assert seen[-1] == 9999 and seen == sorted(seen)


def test_events_are_kept_every_one_and_listed_newest_first():
    queue = EventQueue()
    for k in range(5):
        queue.put(k)
    assert queue.drain() == [0, 1, 2, 3, 4] and queue.drain() == []
    events = EventList(max_lines=3)
    for k in range(5):
        events.add(str(k))
    assert list(events.lines) == ["4", "3", "2"] and events.count == 5


def test_an_event_line_names_kind_parts_joint_and_value():
    line = event_line(1.5, 1, ["block", "peg"], ["peg_insert"], "cylindrical", float("nan"), "formed")
    assert line == "1.500 s  joint formed  block, peg  (cylindrical)  [peg_insert]  - formed"
    assert "12.5" in event_line(0.0, 7, ["peg"], [], "", 12.5, "")
    assert event_line(0.0, 99, [], [], "", float("nan"), "").endswith("kind 99")


def test_the_stiffness_panel_shows_stiffness_ratios_and_band():
    state = StiffnessView("peg", True, False, 120.0, 0.05, True, 0.93, float("nan"), 2, 0, 1.2, 0.01, False)
    text = stiffness_markdown(state)
    assert "**peg** (free space)" in text and "120.0 N/m (clamped)" in text
    assert "0.930 (in band)" in text and "- (not evaluated)" in text and "[0.8, 1.1]" in text
    assert stiffness_markdown(None) == "*no stiffness state yet*"
    assert "nothing" in stiffness_markdown(StiffnessView("", False, False, 0, 0, False, math.nan, math.nan, 0, 0, 0, 0, False))


def test_the_parts_panel_is_in_millimetres():
    text = parts_markdown([("peg", np.array([0.05, 0.0, 0.0155]), True, False)], 2.0)
    assert "t = 2.000 s" in text and "| peg | 50.0, 0.0, 15.5 | held |" in text


def test_quaternion_orders_and_the_z_to_direction_rotation():
    q = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_quat()
    np.testing.assert_allclose(wxyz_to_xyzw(xyzw_to_wxyz(q)), q)
    for direction in ([1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.3, -0.4, 0.5]):
        rotation = Rotation.from_quat(wxyz_to_xyzw(wxyz_z_to(direction)))
        np.testing.assert_allclose(rotation.apply([0.0, 0.0, 1.0]), np.array(direction) / np.linalg.norm(direction), atol=1e-12)


def test_a_joint_glyph_is_drawn_in_the_frame_given():
    parent2world = pose_to_matrix([0.1, 0.0, 0.0], Rotation.from_euler("x", 90, degrees=True).as_quat())
    glyph = joint_glyph("a__b", "cylinder_plane", "a", parent2world, [0.0, 0.0, 0.02], [0.0, 0.0, 1.0],
                        [0.0, 0.0, 0.01], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], np.eye(4), half_length_m=0.01)
    # The parent's z is the world's -y after the rotation about x.
    np.testing.assert_allclose(glyph.axis_segment_m, [[0.1, -0.01, 0.0], [0.1, -0.03, 0.0]], atol=1e-12)
    np.testing.assert_allclose(glyph.plane_center_m, [0.1, -0.01, 0.0], atol=1e-12)
    assert glyph.center_m is None and glyph.parent == "a"
    child2parent = pose_to_matrix([0.0, 0.0, 0.05], [0.0, 0.0, 0.0, 1.0])
    fixed = joint_glyph("a__b", "fixed", "a", np.eye(4), [0] * 3, [0] * 3, [0] * 3, [0] * 3, [0] * 3, child2parent)
    assert fixed.axis_segment_m is None and fixed.plane_center_m is None
    np.testing.assert_allclose(fixed.center_m, [0.0, 0.0, 0.05])


def test_contact_segments_run_along_the_normals():
    segments = contact_segments(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), 0.5)
    np.testing.assert_allclose(segments, [[[0, 0, 0], [0, 0, 0.5]], [[1, 0, 0], [1.5, 0, 0]]])
    assert contact_segments(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0, 2, 3)


def test_the_virtual_hand_checks_its_pose_and_toggles_its_grasp():
    hand = VirtualHand([0.05, 0.0, 0.015])
    position, quaternion, grasping = hand.sample()
    np.testing.assert_allclose(position, [0.05, 0.0, 0.015])
    np.testing.assert_allclose(quaternion, [0, 0, 0, 1])
    assert not grasping and hand.toggle_grasp() and hand.sample()[2]
    hand.set_pose([0.0, 0.0, 0.1], [0.0, 0.0, 0.0, 2.0])  # normalised
    np.testing.assert_allclose(hand.sample()[1], [0, 0, 0, 1])
    for position, quaternion in (([0.0, math.nan, 0.0], [0, 0, 0, 1]), ([0.0, 0.0], [0, 0, 0, 1]), ([0.0] * 3, [0.0] * 4)):
        with pytest.raises(InputError):
            hand.set_pose(position, quaternion)
    np.testing.assert_allclose(hand.sample()[0], [0.0, 0.0, 0.1])  # a rejected pose changes nothing


def test_the_glove_closes_all_joints_alike():
    np.testing.assert_allclose(glove_positions_rad(True, 3), [1.4] * 3)
    np.testing.assert_allclose(glove_positions_rad(False, 2, open_rad=0.2), [0.2] * 2)
    assert highlight_rgb((0.0, 0.5, 1.0, 1.0)) == (128, 191, 255)
