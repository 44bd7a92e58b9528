"""Rule 4: other objects' occlusion regions in the hand block a grasp; the own region does not."""

from __future__ import annotations

import numpy as np
import pytest

from services.grasp.candidates import Candidate
from services.grasp.occluded import OccludedRegions
from services.grasp.validate import GraspValidator, ValidationConfig
from services.robot.kinematics import seeds_toward

TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # hand x along world x, closing along world y
CENTRE = np.array([0.5, 0.0, 0.08])  # contact midpoint, 2 cm below the target's top [m]
# Where the finger at world -y descends beside the 5 cm target: its pads and the space
# around them, 1 cm beyond the pad on each side.
BESIDE_FINGER = ((0.48, -0.07, 0.07), (0.52, -0.03, 0.11))


def _top_down(centre_world: np.ndarray, width_m: float = 0.05) -> Candidate:
    """A top-down candidate with its contact midpoint at `centre_world`."""
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[:3, 3] = centre_world - 0.1037 * TOP_DOWN[:, 2]
    half = 0.5 * width_m * TOP_DOWN[:, 1]
    return Candidate(T, width_m, 1.0, np.stack([centre_world - half, centre_world + half]))


@pytest.fixture(scope="module")
def two_boxes(make_box_cloud) -> dict[int, np.ndarray]:
    """A 5 x 5 x 10 cm target (1) at (0.5, 0, 0.05) and a box (2) 30 cm away along y."""
    target, _ = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.0, 0.05), seed=1)
    other, _ = make_box_cloud((0.05, 0.05, 0.10), (0.5, 0.3, 0.05), seed=2)
    return {1: target, 2: other}


def _validate(robot, points, volume):
    validator = GraspValidator(robot, ValidationConfig(), points, 0.0, volume)
    candidate = _top_down(CENTRE)
    return validator.validate(1, candidate, seeds_toward(robot, CENTRE))


def test_fingers_in_another_objects_region_are_blocked_by_it(
    robot, two_boxes, make_region_volume
) -> None:
    """Voxels hidden by object 2 where a finger descends make the grasp blocked by 2 only."""
    volume = make_region_volume([(*BESIDE_FINGER, [2])])
    result = _validate(robot, two_boxes, volume)
    assert result.status == "blocked" and result.blocking_ids == (2,)
    assert result.q_grasp_rad is not None  # reachable: it counts for blocked-by


def test_every_id_of_a_shared_set_blocks(robot, two_boxes, make_region_volume) -> None:
    """A voxel hidden by objects 2 and 3 together names both as blockers."""
    volume = make_region_volume([(*BESIDE_FINGER, [2, 3])])
    assert _validate(robot, two_boxes, volume).blocking_ids == (2, 3)


@pytest.mark.parametrize("ids", [[1], [1, 2], []])
def test_own_shared_and_background_regions_do_not_block(
    robot, two_boxes, make_region_volume, ids
) -> None:
    """The same voxels hidden by the target (alone or with 2), or by the background only,
    leave the grasp valid: they may be the target's own hidden back, or no object's."""
    volume = make_region_volume([(*BESIDE_FINGER, ids)])
    result = _validate(robot, two_boxes, volume)
    assert result.status == "valid" and result.blocking_ids == ()


def test_no_volume_and_an_empty_volume_change_nothing(robot, two_boxes, make_region_volume) -> None:
    """occlusion=None and a volume with no occluded voxel give the point-only result."""
    assert _validate(robot, two_boxes, None).status == "valid"
    assert _validate(robot, two_boxes, make_region_volume([])).status == "valid"
    assert OccludedRegions.of(None).sets == ()


def test_a_thin_layer_under_the_finger_tips_cannot_slip_between_centres(
    robot, two_boxes, make_region_volume
) -> None:
    """One layer of 1 cm voxels whose cubes reach 2 mm into the inflated finger tips, with
    every centre 3 mm below them, still blocks: voxel centres count as 5 mm balls."""
    tip_z = CENTRE[2] + 0.1037 - 0.1129 - 0.004  # inflated finger tips, world z [m]
    origin = (0.47, -0.08, tip_z - 0.008)  # one layer, centres 3 mm below the tips
    volume = make_region_volume(
        [((0.47, -0.08, tip_z - 0.01), (0.53, -0.03, tip_z), [2])], origin, (6, 5, 1)
    )
    centres, _ = volume.occluded_voxels()
    assert len(centres) == 30 and np.allclose(centres[:, 2], tip_z - 0.003)
    validator = GraspValidator(robot, ValidationConfig(), two_boxes, 0.0, volume)
    T = _top_down(CENTRE).T_world_hand
    local = T[:3, :3].T @ (centres.T - T[:3, 3:4])
    _, in_gap, in_body = validator.hand.classify(local)
    assert not np.any(in_gap | in_body)  # the point test alone would let the tips slip
    assert validator.geometry_status(1, T) == ("blocked", (2,))


def test_regions_group_voxels_by_non_empty_set(make_region_volume) -> None:
    """Groups keep one entry per non-empty set with its voxels; the grid names the group."""
    volume = make_region_volume(
        [((0.4, 0.0, 0.0), (0.42, 0.01, 0.01), []), ((0.5, 0.0, 0.0), (0.53, 0.02, 0.01), [3, 4])]
    )
    regions = OccludedRegions.of(volume)
    assert regions.sets == (frozenset({3, 4}),)
    assert regions.centres_m[0].shape == (6, 3)
    assert np.count_nonzero(regions.group_grid == 0) == 6
    assert np.count_nonzero(regions.group_grid == -1) == regions.group_grid.size - 6
    assert list(regions.blocking(3)) == [False, False]
    assert list(regions.blocking(5)) == [True, False]
