"""The perception service handler: observation in, scene state out."""

from __future__ import annotations

import dataclasses

import numpy as np

from protocol import messages as m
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
    """Visible objects come back sorted with points; the target counts only when big enough."""
    svc = PerceptionService()
    hidden = svc.perceive(m.PerceiveRequest(observation=frame(5), target_id=1))
    seen = svc.perceive(m.PerceiveRequest(observation=frame(200), target_id=1))
    assert [o.object_id for o in seen.objects] == [1, 2]
    assert seen.target_visible and not hidden.target_visible
    box = seen.object(2)
    assert box.pixel_count == 400 and len(box.points_world) > 0
    assert np.allclose(box.centroid_world[2], 0.1, atol=1e-4)
    assert seen.camera_position_world == (0.0, 0.0, 1.0)
