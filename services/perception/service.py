"""Perception as a service: an observation in; object clouds, occlusion volume, boundaries out."""

from __future__ import annotations

import threading

import numpy as np

from protocol import keys as K
from protocol import messages as m
from services.common.service import Endpoint, Service
from services.common.visibility import seen_min_pixels
from services.perception.boundaries import BoundaryConfig, mask_boundaries
from services.perception.occlusion import OcclusionGrid, VolumeConfig
from services.perception.pointcloud import CloudConfig, object_clouds


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


class PerceptionService(Service):
    """Back-projects each instance segment of an RGB-D frame and keeps the episode's volume.

    In simulation the segmentation is the simulator's ground truth; a learned
    segmentation backend for real images plugs in before `object_clouds`. Frames of one
    `episode_id` fuse into one occlusion volume; a new id starts a fresh one, and "" gives
    the volume of the frame alone without touching the episode's.

    Args:
        config: point-cloud extraction settings.
        instance: service instance name.
        volume: occlusion grid settings.
        boundary: mask-boundary settings.
    """

    name = K.PERCEPTION

    def __init__(
        self,
        config: CloudConfig | None = None,
        instance: str = "0",
        volume: VolumeConfig | None = None,
        boundary: BoundaryConfig | None = None,
    ) -> None:
        super().__init__(instance)
        self.config = config or CloudConfig()
        self.volume = volume or VolumeConfig()
        self.boundary = boundary or BoundaryConfig()
        self._lock = threading.Lock()  # guards the episode's grid; handlers run on workers
        self._episode_id = ""
        self._grid = OcclusionGrid(self.volume)  # the episode's fused volume
        self._scratch = OcclusionGrid(self.volume)  # for episode_id "" (keeps no state)

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.PERCEIVE, m.PerceiveRequest, self.perceive)]

    def health_detail(self) -> dict[str, str]:
        v = self.volume
        nx, ny, nz = v.shape
        with self._lock:
            episode, frames = self._episode_id, self._grid.frames
        return {
            "segmentation": "ground-truth instance ids from the observation",
            "occlusion_volume": (
                f"{nx}x{ny}x{nz} voxels of {v.voxel_m} m from {v.lower_m} to {v.upper_m} m, "
                f"surface band {v.surface_band_m} m"
            ),
            "episode": f"{episode!r}, {frames} frames fused",
            "boundaries": f"masks dilated by {self.boundary.dilation_px} px",
        }

    def perceive(self, request: m.PerceiveRequest) -> m.SceneState:
        """Segment, back-project and summarise one observation; fuse it into the volume."""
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
        h, w = obs.depth_m.shape
        need = seen_min_pixels(w, h, self.config.min_pixels_visible)
        visible = target is not None and target.pixel_count >= need
        eye = obs.camera.T_world_camera[:3, 3]
        return m.SceneState(
            stamp_s=obs.stamp_s,
            objects=objects,
            labels=np.ascontiguousarray(obs.segmentation, dtype=np.int32),
            target_id=request.target_id,
            target_visible=bool(visible),
            camera_position_world=(float(eye[0]), float(eye[1]), float(eye[2])),
            occlusion=self._occlusion(request),
            boundaries=mask_boundaries(
                obs.depth_m,
                obs.segmentation,
                obs.camera.K,
                obs.camera.T_world_camera,
                self.boundary,
            ),
        )

    def _occlusion(self, request: m.PerceiveRequest) -> m.OcclusionVolume:
        """Fuse the frame into its episode's grid ("" = a fresh grid) and encode it."""
        obs = request.observation
        with self._lock:
            if request.episode_id:
                grid = self._grid
                if request.episode_id != self._episode_id:
                    grid.reset()  # keeps the cached camera projection
                    self._episode_id = request.episode_id
            else:
                grid = self._scratch
                grid.reset()
            grid.integrate(obs.depth_m, obs.segmentation, obs.camera.K, obs.camera.T_world_camera)
            return grid.to_message()
