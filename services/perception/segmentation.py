"""Where perception's object masks and its target come from: the simulator, or the image.

`gt` (the default in simulation) takes the observation's segmentation, the simulator's
instance ids, and the target by the id the episode gives. `classical` segments the RGB-D
frame itself (`segment_classical`), keeps one id per object over an episode
(`segment_tracker`) and finds the target by its description (`grounding`): nothing of the
simulator's truth is read, so it runs on any RGB-D camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol import messages as m
from services.perception.backends import BACKENDS
from services.perception.grounding import GroundingConfig, boxiness, ground
from services.perception.pointcloud import ObjectCloud
from services.perception.segment_classical import ClassicalConfig, segment
from services.perception.segment_tracker import Tracker


@dataclass(frozen=True)
class Target:
    """Perception's belief about the target in one frame.

    Attributes:
        object_id: the segment believed to be the target (0 = none seen).
        confidence: 0..1.
    """

    object_id: int
    confidence: float


class Segmenter:
    """One backend's masks and target for the frames of one episode after another.

    Args:
        backend: "gt" or "classical".
        classical: settings of the classical segmentation.
        grounding: settings of the target matcher.

    Raises:
        ValueError: an unknown backend.
    """

    def __init__(
        self,
        backend: str = "gt",
        classical: ClassicalConfig | None = None,
        grounding: GroundingConfig | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"segmentation must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self.classical = classical or ClassicalConfig()
        self.grounding = grounding or GroundingConfig()
        self._episode_id = ""
        self._tracker = Tracker()

    @property
    def world_ids(self) -> bool:
        """Whether the labels are the simulator's instance ids."""
        return self.backend == "gt"

    def describe(self) -> str:
        """One line for the health reply."""
        if self.world_ids:
            return "gt: the simulator's instance ids, the target by its id"
        return "classical: RGB-D segmentation, ids tracked per episode, target by its words"

    def labels(self, request: m.PerceiveRequest) -> np.ndarray:
        """The frame's HxW int32 object labels (0 = none).

        With `classical`, frames of one `episode_id` keep their objects' ids; a new id
        starts over, and "" numbers the frame alone without touching the episode's ids.
        """
        obs = request.observation
        if self.world_ids:
            return np.ascontiguousarray(obs.segmentation, dtype=np.int32)
        z = request.table_z_m
        table_z = float(z) if z is not None and math.isfinite(z) else None
        raw = segment(obs.rgb, obs.depth_m, obs.camera.K, obs.camera.T_world_camera, table_z,
                      self.classical)  # fmt: skip
        if not request.episode_id:
            return Tracker().update(raw, obs.depth_m, obs.camera.K, obs.camera.T_world_camera)
        if request.episode_id != self._episode_id:
            self._tracker.reset()
            self._episode_id = request.episode_id
        return self._tracker.update(raw, obs.depth_m, obs.camera.K, obs.camera.T_world_camera)

    def target(
        self, request: m.PerceiveRequest, labels: np.ndarray, clouds: list[ObjectCloud]
    ) -> Target:
        """Which of the frame's objects is the target."""
        if self.world_ids:
            return Target(request.target_id, 1.0)
        kept = [c for c in clouds if len(c.points_world) > 1]
        extents = {c.object_id: float(np.ptp(c.points_world, axis=0).max()) for c in kept}
        boxy = {c.object_id: boxiness(c.normals_world) for c in kept}
        found = ground(request.target_description, request.observation.rgb, labels, extents,
                       boxy, self.grounding)  # fmt: skip
        return Target(found.object_id, found.confidence)
