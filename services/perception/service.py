"""Perception as a service: observation in, per-object world-frame point clouds out."""

from __future__ import annotations

import numpy as np

from protocol import keys as K
from protocol import messages as m
from services.common.service import Endpoint, Service
from services.perception.pointcloud import CloudConfig, object_clouds


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


class PerceptionService(Service):
    """Back-projects each instance segment of an RGB-D frame.

    In simulation the segmentation is the simulator's ground truth; a learned
    segmentation backend for real images plugs in before `object_clouds`.
    """

    name = K.PERCEPTION

    def __init__(self, config: CloudConfig | None = None, instance: str = "0") -> None:
        super().__init__(instance)
        self.config = config or CloudConfig()

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.PERCEIVE, m.PerceiveRequest, self.perceive)]

    def health_detail(self) -> dict[str, str]:
        return {"segmentation": "ground-truth instance ids from the observation"}

    def perceive(self, request: m.PerceiveRequest) -> m.SceneState:
        """Segment, back-project and summarise one observation."""
        obs = request.observation
        clouds = object_clouds(
            obs.depth_m, obs.segmentation, obs.camera.K, obs.camera.T_world_camera, self.config
        )
        objects = [
            m.ObjectSegment(
                object_id=c.object_id,
                pixel_count=c.pixel_count,
                bbox_px=c.bbox_px,
                points_world=c.points_world,
                normals_world=c.normals_world,
                centroid_world=_xyz(c.points_world.mean(axis=0)),
            )
            for c in clouds
            if len(c.points_world) > 0
        ]
        target = next((o for o in objects if o.object_id == request.target_id), None)
        visible = target is not None and target.pixel_count >= self.config.min_pixels_visible
        eye = obs.camera.T_world_camera[:3, 3]
        return m.SceneState(
            stamp_s=obs.stamp_s,
            objects=objects,
            labels=np.ascontiguousarray(obs.segmentation, dtype=np.int32),
            target_id=request.target_id,
            target_visible=bool(visible),
            camera_position_world=(float(eye[0]), float(eye[1]), float(eye[2])),
        )
