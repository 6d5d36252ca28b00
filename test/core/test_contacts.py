"""Contact records: vertex/face for a box resting on a box, edge/edge for crossed edges, stable ids."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from virdas_ros.core.contacts import (
    TYPE_EDGE_EDGE, TYPE_VERTEX_FACE, ContactTracker, MeshFeatures, classify_contact, combine_friction,
)
from virdas_ros.core.errors import InputError


def box_features(extents) -> MeshFeatures:
    mesh = trimesh.creation.box(extents=extents)
    return MeshFeatures.from_mesh(mesh.vertices, mesh.faces)


def pose(position, rotation=None) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = np.eye(3) if rotation is None else rotation
    matrix[:3, 3] = position
    return matrix


def rotation_about(axis, angle_rad) -> np.ndarray:
    return trimesh.transformations.rotation_matrix(angle_rad, axis)[:3, :3]


def test_box_features_are_its_corners_and_twelve_edges():
    features = box_features([1.0, 2.0, 3.0])
    assert len(features.corners) == 8
    assert len(features.edges) == 12  # face diagonals are not edges


def test_corner_of_a_box_on_the_face_of_another_is_vertex_face_with_the_face_normal():
    small, large = box_features([0.1, 0.1, 0.1]), box_features([1.0, 1.0, 0.2])
    small2world, large2world = pose([0.2, 0.1, 0.15]), pose([0.0, 0.0, 0.0])
    corner = np.array([0.25, 0.15, 0.1])
    result = classify_contact(corner, corner, [0, 0, 1], small, small2world, large, large2world, 1e-4)
    assert result.type == TYPE_VERTEX_FACE and result.master == "a" and result.exact
    assert np.allclose(result.position_m, corner) and np.allclose(result.normal, [0, 0, 1])
    # the same contact seen from the other side: the vertex's owner is still the master
    swapped = classify_contact(corner, corner, [0, 0, -1], large, large2world, small, small2world, 1e-4)
    assert swapped.master == "b" and np.allclose(swapped.normal, [0, 0, 1])


def test_crossed_edges_are_edge_edge_with_normal_em_cross_es():
    # lower bar along x, turned 45 deg about x: its top is an edge along x at z = h
    # upper bar along y, turned 45 deg about y: its bottom is an edge along y, resting on it
    half_diagonal = 0.1 / np.sqrt(2.0)
    lower = box_features([1.0, 0.1, 0.1])
    upper = box_features([0.1, 1.0, 0.1])
    lower2world = pose([0.0, 0.0, 0.0], rotation_about([1, 0, 0], np.pi / 4))
    upper2world = pose([0.1, 0.2, 2 * half_diagonal], rotation_about([0, 1, 0], np.pi / 4))
    crossing = np.array([0.1, 0.0, half_diagonal])
    result = classify_contact(crossing, crossing, [0, 0, 1], upper, upper2world, lower, lower2world, 1e-4)
    assert result.type == TYPE_EDGE_EDGE
    assert np.allclose(result.position_m, crossing, atol=1e-9)
    assert abs(result.edge_master @ [0, 1, 0]) == pytest.approx(1.0)
    assert abs(result.edge_slave @ [1, 0, 0]) == pytest.approx(1.0)
    assert np.allclose(result.normal, np.cross(result.edge_master, result.edge_slave))
    assert result.normal @ [0, 0, 1] > 0.99  # from the slave (lower) towards the master (upper)


def test_a_point_inside_a_face_patch_falls_back_to_the_detector_normal():
    a, b = box_features([0.1, 0.1, 0.1]), box_features([1.0, 1.0, 0.2])
    point = np.array([0.0, 0.0, 0.1])
    result = classify_contact(point, point, [0, 0, 1], a, pose([0, 0, 0.15]), b, pose([0, 0, 0]), 1e-4)
    assert not result.exact and result.type == TYPE_VERTEX_FACE and np.allclose(result.normal, [0, 0, 1])


def test_classifier_rejects_non_finite_points():
    a = box_features([0.1, 0.1, 0.1])
    with pytest.raises(InputError, match="contact point on A"):
        classify_contact([np.nan, 0, 0], [0, 0, 0], [0, 0, 1], a, np.eye(4), a, np.eye(4), 1e-4)


def test_tracker_keeps_ids_while_contacts_persist_and_never_reuses_them():
    tracker = ContactTracker()
    ids, added, removed = tracker.update([("a", "b", 0, 1, -1), ("a", "b", 0, 2, -1)])
    assert ids == [1, 2] and added == {1, 2} and not removed
    ids, added, removed = tracker.update([("a", "b", 0, 2, -1), ("a", "b", 0, 3, -1)])
    assert ids == [2, 3] and added == {3} and removed == {1}
    ids, added, removed = tracker.update([("a", "b", 0, 1, -1)])
    assert ids == [4] and removed == {2, 3}


def test_friction_models_combine():
    assert combine_friction(2, 0.5, 2, 0.4) == (2, pytest.approx(0.2))
    assert combine_friction(1, 0.5, 0, 0.4)[0] == 1
    assert combine_friction(0, 0.5, 2, 0.4) == (0, pytest.approx(0.0, abs=1e-12))
