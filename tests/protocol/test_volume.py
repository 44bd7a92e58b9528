"""The occlusion volume's compact wire form: dense grids round-trip, bad grids are refused."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from protocol import messages as m
from protocol.codec import decode, encode
from protocol.errors import DecodeError
from protocol.messages.volume import OCCLUDED, OCCUPIED


def _grid() -> tuple[np.ndarray, np.ndarray, list[list[int]]]:
    rng = np.random.default_rng(3)
    states = rng.integers(0, 4, (6, 5, 4)).astype(np.uint8)
    set_index = np.where(states == OCCLUDED, rng.integers(0, 3, states.shape), 0)
    return states, set_index, [[], [4], [4, 7]]


def _scene(volume: m.OcclusionVolume) -> m.SceneState:
    """An empty scene state carrying `volume`."""
    return m.SceneState(
        stamp_s=0.0,
        objects=[],
        labels=np.zeros((2, 2), np.int32),
        target_id=1,
        target_visible=False,
        camera_position_world=(0.0, 0.0, 1.0),
        occlusion=volume,
    )


def test_dense_grid_round_trips_through_runs() -> None:
    """States and per-voxel occluder sets decode to exactly the dense grid encoded."""
    states, set_index, sets = _grid()
    volume = m.OcclusionVolume.from_dense((0.0, 0.0, 0.7), 0.01, states, set_index, sets)
    np.testing.assert_array_equal(volume.dense_states(), states)
    centres, rows = volume.occluded_voxels()
    np.testing.assert_array_equal(rows, set_index[states == OCCLUDED])
    ijk = np.argwhere(states == OCCLUDED)
    np.testing.assert_allclose(centres, (ijk + 0.5) * 0.01 + [0.0, 0.0, 0.7])


def test_region_volumes_count_every_set_an_object_is_in() -> None:
    """An object's region volume is its occluded voxels (shared ones too) times voxel³."""
    states, set_index, sets = _grid()
    volume = m.OcclusionVolume.from_dense((0.0, 0.0, 0.0), 0.02, states, set_index, sets)
    occluded = set_index[states == OCCLUDED]
    assert volume.region_m3[4] == pytest.approx(np.count_nonzero(occluded >= 1) * 0.02**3)
    assert volume.region_m3[7] == pytest.approx(np.count_nonzero(occluded == 2) * 0.02**3)
    assert len(volume.occluded_by(7)) == np.count_nonzero(occluded == 2)


def test_wire_form_is_plain_msgpack_runs() -> None:
    """Plain msgpack sees run lengths and values, not a dense grid."""
    states = np.full((80, 80, 40), OCCUPIED, np.uint8)
    volume = m.OcclusionVolume.from_dense((0, 0, 0), 0.01, states, np.zeros_like(states), [])
    data = encode(_scene(volume))
    assert len(data) < 2000
    raw = msgpack.unpackb(data, strict_map_key=False)
    assert raw["v"] == m.SceneState.SCHEMA_VERSION  # type: ignore[attr-defined]
    assert raw["occlusion"]["state_runs"]["shape"] == [1]
    assert decode(data, m.SceneState).occlusion.dense_states().shape == (80, 80, 40)


def test_runs_that_do_not_cover_the_grid_are_refused() -> None:
    """A volume whose runs miss voxels fails to decode, naming the struct."""
    states, set_index, sets = _grid()
    volume = m.OcclusionVolume.from_dense((0, 0, 0), 0.01, states, set_index, sets)
    raw = msgpack.unpackb(encode(_scene(volume)), strict_map_key=False)
    raw["occlusion"]["shape"] = [6, 5, 5]
    with pytest.raises(DecodeError, match="voxels") as err:
        decode(msgpack.packb(raw, use_bin_type=True), m.SceneState)
    assert err.value.evidence.get("field") == "occlusion"


def test_boundary_sides_must_be_ordered() -> None:
    """A boundary lists the smaller id first; arrays match the pixel count."""
    side = m.BoundarySide(
        object_id=3,
        pixel_count=1,
        mean_depth_m=1.0,
        normal_z=np.ones(1, np.float32),
        gap_m=np.zeros(1, np.float32),
        dz_m=np.zeros(1, np.float32),
    )
    with pytest.raises(ValueError, match="ordered"):
        m.Boundary(a=side, b=side)
    with pytest.raises(ValueError, match="agree"):
        m.BoundarySide(
            object_id=1,
            pixel_count=2,
            mean_depth_m=1.0,
            normal_z=np.ones(1, np.float32),
            gap_m=np.zeros(1, np.float32),
            dz_m=np.zeros(1, np.float32),
        )
