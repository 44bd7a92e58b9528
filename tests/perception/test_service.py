"""The perception service handler: observation in, scene state out."""

from __future__ import annotations

import dataclasses

import numpy as np

from protocol import messages as m
from protocol.codec import decode, encode
from protocol.messages.volume import FREE, OCCLUDED
from services.perception.occlusion import VolumeConfig
from services.perception.pointcloud import CloudConfig
from services.perception.service import PerceptionService
from tests.perception.test_pointcloud import looking_down
from tests.protocol.samples import observation


def frame(target_pixels: int) -> m.Observation:
    obs = observation(h=48, w=64)
    seg = np.zeros((48, 64), np.int32)
    seg[5:25, 5:25] = 2
    seg.reshape(-1)[2000 : 2000 + target_pixels] = 1
    K = np.array([[500.0, 0, 31.5], [0, 500.0, 23.5], [0, 0, 1]])
    cam = m.CameraInfo(K=K, T_world_camera=looking_down(1.0), width_px=64, height_px=48)
    return dataclasses.replace(
        obs, depth_m=np.full((48, 64), 0.9, np.float32), segmentation=seg, camera=cam
    )


def test_scene_state_lists_objects_and_target_visibility():
    """Visible objects come back sorted with points; the target counts only when big enough.

    The seen threshold scales with the image area: 3000 px at 640x480 is 30 px here."""
    svc = PerceptionService(config=CloudConfig(min_pixels_visible=3000))
    hidden = svc.perceive(m.PerceiveRequest(observation=frame(5), target_id=1))
    seen = svc.perceive(m.PerceiveRequest(observation=frame(200), target_id=1))
    assert [o.object_id for o in seen.objects] == [1, 2]
    assert seen.target_visible and not hidden.target_visible
    box = seen.object(2)
    assert box.pixel_count == 400 and len(box.points_world) > 0
    assert np.allclose(box.centroid_world[2], 0.1, atol=1e-4)
    assert seen.camera_position_world == (0.0, 0.0, 1.0)


# A 6 x 4 x 20 cm grid of 1 cm voxels under the 1 m high downward camera of `frame`.
VOLUME = VolumeConfig(lower_m=(-0.03, -0.02, 0.0), upper_m=(0.03, 0.02, 0.2), voxel_m=0.01)


def wall(height_m: float, label: int) -> m.Observation:
    """`frame` with the whole image one object `label` at world z = `height_m`."""
    obs = frame(0)
    return dataclasses.replace(
        obs,
        depth_m=np.full((48, 64), 1.0 - height_m, np.float32),
        segmentation=np.full((48, 64), label, np.int32),
    )


def perceive(svc: PerceptionService, obs: m.Observation, episode: str) -> m.OcclusionVolume:
    state = svc.perceive(m.PerceiveRequest(observation=obs, target_id=1, episode_id=episode))
    assert state.occlusion is not None
    return state.occlusion


def test_frames_of_one_episode_fuse():
    """Within an episode a voxel seen free stays free when a nearer wall later hides it."""
    svc = PerceptionService(volume=VOLUME)
    perceive(svc, wall(0.055, 5), "ep-1")
    fused = perceive(svc, wall(0.155, 6), "ep-1")
    states = fused.dense_states()
    assert np.all(states[:, :, 6:15] == FREE)  # seen free before the nearer wall
    assert np.all(states[:, :, :5] == OCCLUDED) and fused.occluder_sets == [[6]]


def test_empty_episode_and_new_episode_do_not_fuse():
    """episode_id "" gives the frame alone and leaves the episode; a new id starts afresh."""
    svc = PerceptionService(volume=VOLUME)
    alone = perceive(PerceptionService(volume=VOLUME), wall(0.155, 6), "")
    perceive(svc, wall(0.055, 5), "ep-1")
    np.testing.assert_array_equal(
        perceive(svc, wall(0.155, 6), "").dense_states(), alone.dense_states()
    )
    kept = perceive(svc, wall(0.155, 6), "ep-1").dense_states()
    assert np.all(kept[:, :, 6:15] == FREE)  # ep-1 still remembers its first frame
    fresh = perceive(svc, wall(0.155, 6), "ep-2")
    np.testing.assert_array_equal(fresh.dense_states(), alone.dense_states())
    assert np.all(fresh.dense_states()[:, :, 6:15] == OCCLUDED)


def test_scene_state_with_volume_and_boundaries_survives_the_codec():
    """A SceneState's occlusion volume and boundaries decode to what was encoded."""
    obs = frame(0)
    obs.segmentation[25:35, 5:25] = 1  # the target, just below box 2 in the image
    obs.depth_m[25:35, 5:25] = 0.95
    state = PerceptionService(volume=VOLUME).perceive(
        m.PerceiveRequest(observation=obs, target_id=1, episode_id="ep")
    )
    back = decode(encode(state), m.SceneState)
    assert back.occlusion is not None and state.occlusion is not None
    np.testing.assert_array_equal(back.occlusion.dense_states(), state.occlusion.dense_states())
    assert back.occlusion.occluder_sets == state.occlusion.occluder_sets
    assert back.occlusion.region_m3 == state.occlusion.region_m3
    assert [(b.a.object_id, b.b.object_id) for b in back.boundaries] == [(1, 2)]
    assert back.boundaries[0].a.pixel_count == state.boundaries[0].a.pixel_count > 0


def test_health_names_the_volume():
    """The health detail states the grid size and voxel edge."""
    detail = PerceptionService(volume=VOLUME).health_detail()
    assert detail["occlusion_volume"].startswith("6x4x20 voxels of 0.01 m")
