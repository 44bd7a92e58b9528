"""Tests of pick-request obstacles (services/motion/scene.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from protocol.errors import InvalidRequest, NotFound
from services.motion.scene import BinBox, PickScene, attach, neighbour_top_z


def test_bin_surface_points_cover_walls_and_floor():
    """Bin points span the inner box from floor to wall top, spaced at most 1 cm."""
    box = BinBox.from_description([0.35, -0.62, 0.0], [0.30, 0.26, 0.10], 0.10)
    points = box.surface_points(0.01)
    assert np.allclose(points.min(axis=0), [0.20, -0.75, 0.0])
    assert np.allclose(points.max(axis=0), [0.50, -0.49, 0.10])
    _, nearest = cKDTree(points).query(points, k=2)
    assert np.max(np.linalg.norm(points - points[nearest[:, 1]], axis=1)) <= 0.01 + 1e-9
    with pytest.raises(InvalidRequest):
        BinBox.from_description([0.0, 0.0], [0.3, 0.2], 0.1)


def test_scene_subsets_drop_target_and_side_contacts():
    """The lift tree drops a neighbour's points touching the target's side, not those above."""
    target = np.array([[0.5, 0.0, z] for z in np.linspace(0.0, 0.06, 7)])
    touching = np.array([[0.505, 0.0, 0.03]])  # 5 mm beside the target
    above = np.array([[0.5, 0.0, 0.065]])  # 5 mm above its top
    far = np.array([[0.8, 0.2, 0.03]])
    points = {1: target, 2: np.concatenate([touching, above, far])}
    scene = PickScene.build(points, 1, None, bin_spacing_m=0.01, contact_m=0.01)
    assert scene.all_tree.n == 10 and scene.others_tree.n == 3 and scene.lift_tree.n == 2
    assert np.allclose(np.sort(scene.lift_tree.data[:, 2]), [0.03, 0.065])
    with pytest.raises(NotFound):
        PickScene.build(points, 7, None, bin_spacing_m=0.01, contact_m=0.01)
    with pytest.raises(InvalidRequest):
        PickScene.build({1: np.zeros((4, 2))}, 1, None, bin_spacing_m=0.01, contact_m=0.01)


def test_attach_expresses_points_in_hand_frame():
    """Attached points are the target's points seen from the hand, thinned per voxel."""
    T_world_hand = np.eye(4)
    T_world_hand[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T_world_hand[:3, 3] = [0.5, 0.0, 0.13]
    points = np.array([[0.502, 0.0, 0.028], [0.504, 0.0, 0.026], [0.525, 0.0, 0.005]])
    hand = attach(points, T_world_hand, 0.01)
    assert len(hand) == 2
    assert np.allclose(hand[0], [0.002, 0.0, 0.102])
    assert np.allclose(hand[-1], [0.025, 0.0, 0.125])


def test_clouds_over_the_bin_extrude_to_its_floor():
    """A seen top over the bin gets a column to the bin floor, one on the table to the table."""
    box = BinBox.from_description([0.35, -0.62, -0.12], [0.30, 0.26], 0.20)
    in_bin = np.array([[0.35, -0.62, 0.05]])
    on_table = np.array([[0.5, 0.0, 0.05]])
    scene = PickScene.build(
        {1: on_table, 2: in_bin}, 1, box, bin_spacing_m=0.01, contact_m=0.01, table_z_m=0.0
    )
    contents = scene.bin_contents_m
    assert contents[:, 2].min() == pytest.approx(-0.12, abs=0.01)
    assert np.allclose(contents[:, :2], [0.35, -0.62])
    assert scene.target_m[:, 2].min() == pytest.approx(0.0, abs=0.01)


def test_neighbour_top_is_the_highest_point_beside_the_target():
    """Points within the reach beside the target count, farther ones do not."""
    target = np.array([[0.5, 0.0, z] for z in np.linspace(0.0, 0.1, 11)])
    beside = np.array([[0.52, 0.0, 0.18]])  # 2 cm beside, taller
    far = np.array([[0.6, 0.0, 0.5]])
    tree = cKDTree(np.concatenate([beside, far]))
    assert neighbour_top_z(target, tree, 0.025) == pytest.approx(0.18)
    assert neighbour_top_z(target, tree, 0.01) is None
    assert neighbour_top_z(target, None, 0.025) is None
