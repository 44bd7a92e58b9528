"""Tests of unseen space in pick planning (services/motion/occluded.py and PickScene)."""

from __future__ import annotations

import numpy as np

from protocol import messages as m
from protocol.messages.volume import OCCLUDED
from services.motion.occluded import OccludedSpace, clear_near, reconstruct
from services.motion.scene import PickScene


def _volume() -> m.OcclusionVolume:
    """A 10x10x5 grid of 1 cm at the origin: x 0-2 cm hidden by 1, x 5-6 cm by 2 and 1+2,
    x 9 cm by the background only."""
    states = np.ones((10, 10, 5), np.uint8)
    index = np.zeros(states.shape, np.int64)
    states[0:2] = OCCLUDED  # row 0: {1}
    states[5:7] = OCCLUDED
    states[9] = OCCLUDED
    index[5] = 1  # {2}
    index[6] = 2  # {1, 2}
    index[9] = 3  # {}
    sets = [[1], [2], [1, 2], []]
    return m.OcclusionVolume.from_dense((0.0, 0.0, 0.0), 0.01, states, index, sets)


def test_voxels_in_the_picked_objects_region_are_not_its_obstacles():
    """For a pick of 1, voxels whose set holds 1 are its own; those hidden by other objects
    are obstacles; those hidden by the background alone are neither."""
    space = OccludedSpace.of(_volume(), 1)
    assert len(space.own_m) == 3 * 50 and len(space.obstacles_m) == 50  # 50 voxels per x slab
    assert np.allclose(space.obstacles_m[:, 0], 0.055)
    plain = OccludedSpace.of(_volume(), None)
    assert len(plain.obstacles_m) == 200 and len(plain.own_m) == 0
    assert len(OccludedSpace.of(None, 1).obstacles_m) == 0


def test_hull_takes_the_own_region_only_near_the_seen_points():
    """The rebuilt object spans its front face and the hidden voxels within reach behind it."""
    face = np.array([[0.0, y, z] for y in np.linspace(0, 0.04, 5) for z in np.linspace(0, 0.04, 5)])
    behind = np.array([[x, 0.02, 0.02] for x in (0.03, 0.2)])  # 3 cm and 20 cm behind
    hull = reconstruct(face, behind, reach_m=0.05, spacing_m=0.01)
    assert hull[:, 0].max() == np.float64(0.03)
    assert len(hull) > len(face)
    flat = reconstruct(face, np.zeros((0, 3)), reach_m=0.05, spacing_m=0.01)
    assert flat is face  # a flat face has no volume to rebuild


def test_clear_near_drops_only_points_close_to_the_body():
    """Obstacles within the clearing distance of the body go; farther ones stay."""
    body = np.zeros((1, 3))
    obstacles = np.array([[0.015, 0, 0], [0.03, 0, 0]])
    assert np.allclose(clear_near(obstacles, body, 0.02), [[0.03, 0, 0]])


def test_pick_scene_puts_occluded_voxels_in_approach_and_carry_trees():
    """Approach avoids others' occluded voxels; the carry tree is cleared near the target."""
    target = np.array([[0.0, y, z] for y in (0.0, 0.09) for z in (0.0, 0.04)] + [[0.01, 0.05, 0.0]])
    neighbour = np.array([[0.5, 0.5, 0.0]])
    space = OccludedSpace.of(_volume(), 1)
    scene = PickScene.build(
        {1: target, 2: neighbour}, 1, None, bin_spacing_m=0.01, contact_m=0.01, occluded=space
    )
    assert scene.all_tree.n == len(target) + 1 + 50
    assert scene.others_tree.n == 1  # the grasp line sees only surfaces
    # The hull takes the own voxels at x = 0.5 and 1.5 cm (those at 6.5 cm are out of
    # reach), so the obstacles at x = 5.5 cm are 4 cm from it: kept at 2 cm, cleared at 5 cm.
    assert np.isclose(scene.target_hull_m[:, 0].max(), 0.015)
    assert scene.carry_tree.n == 1 + 50
    cleared = PickScene.build(
        {1: target, 2: neighbour},
        1,
        None,
        bin_spacing_m=0.01,
        contact_m=0.01,
        occluded=space,
        hull_clear_m=0.05,
    )
    assert cleared.carry_tree.n == 1
    bare = PickScene.build({1: target, 2: neighbour}, 1, None, bin_spacing_m=0.01, contact_m=0.01)
    assert bare.all_tree.n == len(target) + 1 and bare.target_hull_m is bare.target_m
