"""Perception as a service: an observation in; object clouds, occlusion volume, boundaries out."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.errors import InvalidRequest
from services.common.service import Endpoint, Service
from services.common.visibility import seen_min_pixels
from services.perception.bin_contents import bin_contents
from services.perception.boundaries import BoundaryConfig, mask_boundaries
from services.perception.occlusion import OcclusionGrid, VolumeConfig
from services.perception.pointcloud import CloudConfig, object_clouds
from services.perception.segmentation import Segmenter


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


# Instance ids index per-label tables (`scipy.ndimage.find_objects` makes one entry per id up
# to the largest), so an id of 2**31 would ask for gigabytes; scenes number objects from 1.
MAX_INSTANCE_ID = 65535


def check_observation(obs: m.Observation) -> None:
    """Refuse a frame that back-projection cannot use, naming the field.

    Raises:
        InvalidRequest: an empty image; depth or segmentation of another size than the
            RGB image; a focal length that is not finite and positive, or another camera
            value that is not finite; a negative or non-finite depth (0 = no return is
            fine); a segmentation id above `MAX_INSTANCE_ID`.
    """
    h, w = obs.rgb.shape[:2]
    if h == 0 or w == 0:
        raise InvalidRequest(f"the image is {w}x{h} px", field="observation.rgb")
    for name, image in (("depth_m", obs.depth_m), ("segmentation", obs.segmentation)):
        if image.shape != (h, w):
            raise InvalidRequest(
                f"{name} is {image.shape}, the RGB image is {(h, w)}",
                field=f"observation.{name}",
            )
    K = obs.camera.K
    if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0):
        raise InvalidRequest(
            f"focal lengths must be finite and > 0, got fx={K[0, 0]} fy={K[1, 1]}",
            field="observation.camera.K",
        )
    if not np.isfinite(obs.camera.T_world_camera).all():
        raise InvalidRequest("the pose is not finite", field="observation.camera.T_world_camera")
    if not np.isfinite(obs.depth_m).all():
        raise InvalidRequest("depth is NaN or inf", field="observation.depth_m")
    lowest = float(obs.depth_m.min())
    if lowest < 0:
        raise InvalidRequest(
            f"depth must be >= 0 [m] (0 = no return), got {lowest}", field="observation.depth_m"
        )
    highest = int(obs.segmentation.max())
    if highest > MAX_INSTANCE_ID:
        raise InvalidRequest(
            f"instance id {highest} above {MAX_INSTANCE_ID}", field="observation.segmentation"
        )


class PerceptionService(Service):
    """Back-projects each instance segment of an RGB-D frame and keeps the episode's volume.

    The object masks and the target come from `segmenter` (`segmentation.py`): the
    simulator's ground truth (the default), or the classical RGB-D backend that reads only
    the images. Frames of one `episode_id` fuse into one occlusion volume (and keep their
    objects' ids); a new id starts a fresh one, and "" gives the volume of the frame alone
    without touching the episode's.

    Args:
        config: point-cloud extraction settings.
        instance: service instance name.
        volume: occlusion grid settings.
        boundary: mask-boundary settings.
        segmenter: where masks and target come from (default: the simulator's truth).
        ns: the cell's namespace (where the `remote` segmenter is asked).
    """

    name = K.PERCEPTION

    def __init__(
        self,
        config: CloudConfig | None = None,
        instance: str = "0",
        volume: VolumeConfig | None = None,
        boundary: BoundaryConfig | None = None,
        segmenter: Segmenter | None = None,
        ns: str = "cell0",
    ) -> None:
        super().__init__(instance)
        self.ns = ns
        self.segmenter = segmenter or Segmenter()
        self.config = config or CloudConfig()
        self.volume = volume or VolumeConfig()
        self.boundary = boundary or BoundaryConfig()
        self._lock = threading.Lock()  # guards the episode's grid; handlers run on workers
        self._episode_id = ""
        self._grid = OcclusionGrid(self.volume)  # the episode's fused volume
        self._scratch = OcclusionGrid(self.volume)  # for episode_id "" (keeps no state)

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.PERCEIVE, m.PerceiveRequest, self.perceive)]

    def on_connect(self, client: Any) -> None:
        self.segmenter.connect(client, self.ns)

    def health_detail(self) -> dict[str, str]:
        v = self.volume
        nx, ny, nz = v.shape
        with self._lock:
            episode, frames = self._episode_id, self._grid.frames
        return {
            "segmentation": self.segmenter.describe(),
            "occlusion_volume": (
                f"{nx}x{ny}x{nz} voxels of {v.voxel_m} m from {v.lower_m} to {v.upper_m} m, "
                f"surface band {v.surface_band_m} m"
            ),
            "episode": f"{episode!r}, {frames} frames fused",
            "boundaries": f"masks dilated by {self.boundary.dilation_px} px",
        }

    def perceive(self, request: m.PerceiveRequest) -> m.SceneState:
        """Segment, back-project and summarise one observation; fuse it into the volume.

        Raises:
            InvalidRequest: the observation is unusable (`check_observation`).
        """
        obs = request.observation
        check_observation(obs)
        with self._lock:  # the segmenter's tracker is the episode's, like the grid
            frame = self.segmenter.frame(request)
        labels = frame.labels
        clouds = object_clouds(
            obs.depth_m, labels, obs.camera.K, obs.camera.T_world_camera, self.config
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
        belief = self.segmenter.target(request, frame, clouds)
        target = next((o for o in objects if o.object_id == belief.object_id), None)
        h, w = obs.depth_m.shape
        need = seen_min_pixels(w, h, self.config.min_pixels_visible)
        visible = target is not None and target.pixel_count >= need
        eye = obs.camera.T_world_camera[:3, 3]
        return m.SceneState(
            stamp_s=obs.stamp_s,
            objects=objects,
            labels=labels,
            target_id=belief.object_id,
            target_visible=bool(visible),
            camera_position_world=(float(eye[0]), float(eye[1]), float(eye[2])),
            occlusion=self._occlusion(request, labels),
            boundaries=mask_boundaries(
                obs.depth_m,
                labels,
                obs.camera.K,
                obs.camera.T_world_camera,
                self.boundary,
            ),
            world_ids=self.segmenter.world_ids,
            target_confidence=belief.confidence if visible else 0.0,
            bin_contents_world=None
            if request.bin is None or self.segmenter.world_ids
            else bin_contents(obs.depth_m, obs.camera.K, obs.camera.T_world_camera, request.bin),
        )

    def _occlusion(self, request: m.PerceiveRequest, labels: np.ndarray) -> m.OcclusionVolume:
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
            grid.integrate(obs.depth_m, labels, obs.camera.K, obs.camera.T_world_camera)
            return grid.to_message()
