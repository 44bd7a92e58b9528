"""The occlusion grid: per-frame classification, occluder sets, region volumes and fusion."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ConfigError, InvalidRequest
from protocol.messages.volume import FREE, OCCLUDED, OCCUPIED, UNKNOWN, OcclusionVolume
from services.perception.occlusion import OcclusionGrid, VolumeConfig
from services.robot.model import load_robot
from services.sim.camera import Frame
from services.sim.scene import BinSpec, BoxShape, ObjectSpec, Pose, Scene, TableSpec, TargetSpec
from services.sim.simulator import OBSERVE_Q, Simulator
from tests.perception.test_pointcloud import looking_down

# A camera 1 m above the origin looking down on a 20 x 20 x 50 cm grid of 2 cm voxels.
K_DOWN = np.array([[200.0, 0.0, 63.5], [0.0, 200.0, 63.5], [0.0, 0.0, 1.0]])
SMALL = VolumeConfig(lower_m=(-0.1, -0.1, 0.0), upper_m=(0.1, 0.1, 0.5), voxel_m=0.02)
FRONT, BACK, TALL, SHORT = 1, 2, 3, 4


def wall(height_m: float, label: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Depth [m] and labels of a horizontal wall at world z = `height_m` filling the image."""
    depth = np.full((128, 128), 1.0 - height_m, np.float32)
    return depth, np.full((128, 128), label, np.int32)


def integrate(grid: OcclusionGrid, depth: np.ndarray, labels: np.ndarray) -> OcclusionVolume:
    grid.integrate(depth, labels, K_DOWN, looking_down(1.0))
    return grid.to_message()


def voxel(volume: OcclusionVolume, point_m) -> tuple[int, list[int] | None]:
    """State of the voxel holding `point_m` [m] and its occluder set (None if not occluded)."""
    ijk = np.floor((np.asarray(point_m) - volume.origin_m) / volume.voxel_m).astype(int)
    states = volume.dense_states()
    state = int(states[tuple(ijk)])
    if state != OCCLUDED:
        return state, None
    flat = np.ravel_multi_index(tuple(ijk), volume.shape)
    row = np.searchsorted(np.flatnonzero(states.reshape(-1) == OCCLUDED), flat)
    return state, volume.occluder_sets[int(volume.occluded_set[row])]


def test_wall_splits_the_grid_into_free_occupied_and_occluded():
    """Above a wall at z = 0.25 m voxels are free, at it occupied, below it hidden by it."""
    volume = integrate(OcclusionGrid(SMALL), *wall(0.25))
    states = volume.dense_states()
    assert volume.shape == (10, 10, 25)
    assert np.all(states[:, :, 13:] == FREE)
    assert np.all(states[:, :, 12] == OCCUPIED)
    assert np.all(states[:, :, :12] == OCCLUDED)
    assert volume.occluder_sets == [[5]]
    assert volume.region_m3 == {5: pytest.approx(10 * 10 * 12 * 0.02**3)}


def test_background_hides_with_the_empty_set():
    """Voxels behind a background (label 0) surface are occluded by nobody."""
    volume = integrate(OcclusionGrid(SMALL), *wall(0.25, label=0))
    assert np.count_nonzero(volume.dense_states() == OCCLUDED) == 10 * 10 * 12
    assert volume.occluder_sets == [[]] and volume.region_m3 == {}


def test_voxels_behind_a_silhouette_seam_carry_both_objects():
    """Behind two walls meeting at a seam, seam voxels get both ids, far ones only their own."""
    depth, labels = wall(0.25, label=5)
    labels[:, 60:] = 6  # columns >= 60 see world x > -0.018 m
    volume = integrate(OcclusionGrid(SMALL), depth, labels)
    assert voxel(volume, (-0.09, 0.0, 0.1)) == (OCCLUDED, [5])
    assert voxel(volume, (0.09, 0.0, 0.1)) == (OCCLUDED, [6])
    assert voxel(volume, (-0.01, 0.0, 0.1)) == (OCCLUDED, [5, 6])
    hidden = 10 * 10 * 12 * 0.02**3
    assert volume.region_m3[5] + volume.region_m3[6] > hidden + 1e-9


def test_no_return_and_outside_the_image_stay_unknown():
    """Pixels without depth and voxels outside the view give unknown, never free."""
    depth, labels = wall(0.25)
    depth[:, 64:] = 0.0  # right half: no return
    wide = VolumeConfig(lower_m=(-0.1, -0.6, 0.0), upper_m=(0.1, 0.1, 0.5), voxel_m=0.02)
    volume = integrate(OcclusionGrid(wide), depth, labels)
    assert voxel(volume, (0.09, 0.0, 0.4))[0] == UNKNOWN
    assert voxel(volume, (-0.09, 0.0, 0.4))[0] == FREE
    assert voxel(volume, (0.0, -0.55, 0.4))[0] == UNKNOWN  # beyond the image's edge


def test_seen_free_stays_free_and_occluded_takes_the_new_set():
    """A nearer wall later: voxels seen free stay free; hidden ones switch to the new occluder."""
    grid = OcclusionGrid(SMALL)
    integrate(grid, *wall(0.25, label=5))
    volume = integrate(grid, *wall(0.35, label=7))
    states = volume.dense_states()
    assert np.all(states[:, :, 13:17] == FREE)  # free in frame 1, below the new wall in frame 2
    assert np.all(states[:, :, 17] == OCCUPIED)
    assert np.all(states[:, :, :13] == OCCLUDED)
    assert volume.occluder_sets == [[7]]
    assert grid.frames == 2


def test_a_removed_occluder_leaves_every_set():
    """After the wall is gone and the table shows, its id is in no set and has no region."""
    grid = OcclusionGrid(SMALL)
    integrate(grid, *wall(0.25, label=5))
    volume = integrate(grid, *wall(0.05, label=0))
    states = volume.dense_states()
    assert np.all(states[:, :, 3:] == FREE) and np.all(states[:, :, 2] == OCCUPIED)
    assert volume.occluder_sets == [[]] and 5 not in volume.region_m3


def test_a_blind_frame_changes_nothing_and_reset_forgets():
    """A frame with no depth keeps the volume; reset makes every voxel unknown again."""
    grid = OcclusionGrid(SMALL)
    before = integrate(grid, *wall(0.25))
    after = integrate(grid, np.zeros((128, 128), np.float32), np.zeros((128, 128), np.int32))
    np.testing.assert_array_equal(after.dense_states(), before.dense_states())
    assert after.occluder_sets == before.occluder_sets
    grid.reset()
    assert np.all(grid.to_message().dense_states() == UNKNOWN) and grid.frames == 0


def test_bad_inputs_raise_torc_errors():
    """Mismatched images raise InvalidRequest; an empty workspace box raises ConfigError."""
    with pytest.raises(InvalidRequest):
        OcclusionGrid(SMALL).integrate(
            np.ones((4, 4), np.float32), np.zeros((4, 5), np.int32), K_DOWN, np.eye(4)
        )
    with pytest.raises(ConfigError):
        VolumeConfig(lower_m=(0.0, 0.0, 0.5), upper_m=(1.0, 1.0, 0.5))


def test_default_grid_covers_the_table_top_in_centimetre_voxels():
    """The default volume is the 0.7 x 0.9 m table top up to 0.4 m in 1 cm voxels."""
    assert VolumeConfig().shape == (70, 90, 40)


def _boxes(*boxes: tuple[int, tuple[float, float], tuple[float, float, float]]) -> Scene:
    red = (0.8, 0.2, 0.2, 1.0)
    objects = tuple(
        ObjectSpec(oid, f"box_{oid}", BoxShape(size), Pose((x, y, 0.0)), 0.25, 0.8, red)
        for oid, (x, y), size in boxes
    )
    return Scene("boxes", 0, "", TableSpec(), BinSpec(), TargetSpec(BACK, "a box"), objects)


def box_pair_scene() -> Scene:
    """A small box in front of (nearer the camera than) a wider, taller one, plus a tall box
    and a short box on their own."""
    return _boxes(
        (FRONT, (0.52, 0.0), (0.06, 0.06, 0.10)),
        (BACK, (0.62, 0.0), (0.06, 0.14, 0.20)),
        (TALL, (0.60, 0.30), (0.06, 0.06, 0.30)),
        (SHORT, (0.60, -0.30), (0.06, 0.06, 0.06)),
    )


@pytest.fixture(scope="module")
def renders() -> tuple[Frame, Frame]:
    """The box-pair scene, then the same with the front box moved out of view."""
    sim = Simulator(box_pair_scene(), load_robot())
    sim.reset(OBSERVE_Q)
    with_front = sim.render()
    poses = sim.object_poses()
    sim.place_objects({oid: T for oid, T in poses.items() if oid != FRONT})
    return with_front, sim.render()


def _fused(*frames: Frame) -> list[OcclusionVolume]:
    grid, out = OcclusionGrid(), []
    for f in frames:
        grid.integrate(f.depth_m, f.segmentation, f.K, f.T_world_camera)
        out.append(grid.to_message())
    return out


BEHIND_FRONT = (0.57, 0.0, 0.025)  # between the boxes, in the front box's shadow [m]


def test_voxels_behind_the_front_box_carry_its_id(renders):
    """A voxel in the front box's shadow is occluded by it; some voxels by both boxes."""
    (volume,) = _fused(renders[0])
    state, ids = voxel(volume, BEHIND_FRONT)
    assert state == OCCLUDED and FRONT in ids
    assert any({FRONT, BACK} <= set(s) for s in volume.occluder_sets)
    assert volume.region_m3[TALL] > 2 * volume.region_m3[SHORT] > 0


def test_moving_the_front_box_away_clears_its_occlusion(renders):
    """Re-integrating without the front box frees its shadow and drops its id everywhere."""
    before, after = _fused(*renders)
    assert FRONT in before.region_m3
    assert voxel(after, BEHIND_FRONT) == (FREE, None)
    assert all(FRONT not in s for s in after.occluder_sets)
    assert FRONT not in after.region_m3 and BACK in after.region_m3
