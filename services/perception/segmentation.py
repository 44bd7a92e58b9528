"""Where perception's object masks and its target come from: the simulator, or the image.

`gt` (the default in simulation) takes the observation's segmentation, the simulator's
instance ids, and the target by the id the episode gives. `classical` segments the RGB-D
frame itself (`segment_classical`), keeps one id per object over an episode
(`segment_tracker`) and finds the target by its description (`grounding`): nothing of the
simulator's truth is read, so it runs on any RGB-D camera. `remote` asks the GPU server's
segmenter (`services.segmenter`, Grounded SAM 2) for the masks and the target, and keeps
one id per object over an episode like `classical`.

Without the simulator's ids, grounding `vlm` instead asks the VLM gateway to point at the
described object (`pointing`), and the segment under its points is the target.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.deadlines import deadline
from protocol.errors import InvalidRequest, ServiceUnavailable
from services.perception.backends import BACKENDS, GROUNDINGS
from services.perception.grounding import GroundingConfig, boxiness, ground
from services.perception.pointcloud import ObjectCloud
from services.perception.pointing import Pointer, PointingConfig, target_at
from services.perception.segment_classical import ClassicalConfig, segment
from services.perception.segment_tracker import Tracker

SEGMENT_TIMEOUT_S = 15.0  # one frame on the GPU server, at most (less when the caller's is)
DEADLINE_MARGIN_S = 1.0  # left of the caller's budget to build the scene state
MAX_REMOTE_SEGMENTS = 1024  # more objects than a table holds: a broken segmenter


@dataclass(frozen=True)
class Target:
    """Perception's belief about the target in one frame.

    Attributes:
        object_id: the segment believed to be the target (0 = none seen).
        confidence: 0..1.
    """

    object_id: int
    confidence: float


@dataclass(frozen=True)
class Frame:
    """One frame's object labels, and the target when the backend names it with them.

    Attributes:
        labels: HxW int32 object labels (0 = none).
        target: the remote segmenter's target; None: found from the objects (`target`).
    """

    labels: np.ndarray
    target: Target | None = None


class Segmenter:
    """One backend's masks and target for the frames of one episode after another.

    Args:
        backend: "gt", "classical" or "remote".
        classical: settings of the classical segmentation.
        grounding: settings of the target matcher.
        target_by: how the target is found without the simulator's ids: "words" (the
            backend's own: the word matcher, or the remote segmenter's description box)
            or "vlm" (the VLM gateway points at it).
        pointing: settings of the "vlm" grounding.

    Raises:
        ValueError: an unknown backend or grounding.
    """

    def __init__(
        self,
        backend: str = "gt",
        classical: ClassicalConfig | None = None,
        grounding: GroundingConfig | None = None,
        target_by: str = "words",
        pointing: PointingConfig | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"segmentation must be one of {BACKENDS}, got {backend!r}")
        if target_by not in GROUNDINGS:
            raise ValueError(f"grounding must be one of {GROUNDINGS}, got {target_by!r}")
        self.backend = backend
        self.target_by = target_by
        self.pointer = Pointer(pointing)
        self.classical = classical or ClassicalConfig()
        self.grounding = grounding or GroundingConfig()
        self._episode_id = ""
        self._tracker = Tracker()
        self._client: Any = None  # the bus, for `remote`
        self._segment_key = ""

    def connect(self, client: Any, ns: str) -> None:
        """The bus client and cell namespace `remote` reaches the segmenter through."""
        self._client = client
        self._segment_key = K.Keys(ns).endpoint(K.SEGMENTER, K.SEGMENT)
        self.pointer.connect(client, ns)

    @property
    def world_ids(self) -> bool:
        """Whether the labels are the simulator's instance ids."""
        return self.backend == "gt"

    def describe(self) -> str:
        """One line for the health reply."""
        if self.world_ids:
            return "gt: the simulator's instance ids, the target by its id"
        target = "target by its words" if self.target_by == "words" else "target by VLM points"
        if self.backend == "remote":
            where = self._segment_key or "not connected"
            return f"remote: the GPU server's segmenter ({where}), {target}"
        return f"classical: RGB-D segmentation, ids tracked per episode, {target}"

    def frame(self, request: m.PerceiveRequest) -> Frame:
        """The frame's object labels (and, with `remote`, its target).

        Without the simulator's ids, frames of one `episode_id` keep their objects' ids; a
        new id starts over, and "" numbers the frame alone without touching the episode's.

        Raises:
            ServiceUnavailable, RequestTimeout: `remote` and the segmenter is not there, has
                no model, or did not answer in time.
            InvalidRequest: `remote` and the segmenter's labels do not fit the image.
        """
        obs = request.observation
        if self.world_ids:
            return Frame(np.ascontiguousarray(obs.segmentation, dtype=np.int32))
        if self.backend == "remote":
            reply = self._segment_remote(request)
            raw, target_label = reply.labels, reply.target_label
        else:
            z = request.table_z_m
            table_z = float(z) if z is not None and math.isfinite(z) else None
            raw = segment(obs.rgb, obs.depth_m, obs.camera.K, obs.camera.T_world_camera,
                          table_z, self.classical)  # fmt: skip
        tracker = self._tracker
        if not request.episode_id:
            tracker = Tracker()
        elif request.episode_id != self._episode_id:
            self._tracker.reset()
            self._episode_id = request.episode_id
        labels = tracker.update(raw, obs.depth_m, obs.camera.K, obs.camera.T_world_camera)
        if self.backend != "remote":
            return Frame(labels)
        if target_label == 0:
            return Frame(labels, Target(0, 0.0))
        return Frame(labels, Target(int(labels[raw == target_label][0]), reply.target_score))

    def _segment_remote(self, request: m.PerceiveRequest) -> m.SegmentReply:
        """The segmenter's answer for this frame, checked against the image."""
        if self._client is None:
            raise ServiceUnavailable("perception is not connected to the bus, so no segmenter")
        budget = min(SEGMENT_TIMEOUT_S, deadline() - time.monotonic() - DEADLINE_MARGIN_S)
        if budget <= 0:
            raise ServiceUnavailable("no time left of the caller's budget to ask the segmenter")
        reply: m.SegmentReply = self._client.call(
            self._segment_key,
            m.SegmentRequest(rgb=request.observation.rgb,
                             target_description=request.target_description),
            m.SegmentReply,
            budget,
        )  # fmt: skip
        shape = request.observation.rgb.shape[:2]
        n = len(reply.scores)
        if n > MAX_REMOTE_SEGMENTS:
            raise InvalidRequest(
                f"the segmenter found {n} objects, at most {MAX_REMOTE_SEGMENTS}",
                field="SegmentReply.scores",
            )
        if (
            reply.labels.shape != shape
            or int(reply.labels.min(initial=0)) < 0
            or (int(reply.labels.max(initial=0)) > n or not 0 <= reply.target_label <= n)
        ):
            raise InvalidRequest(
                f"the segmenter's labels do not fit the image: {reply.labels.shape} for "
                f"{shape}, {n} objects, target label {reply.target_label}",
                field="SegmentReply.labels",
            )
        if reply.target_label and not (reply.labels == reply.target_label).any():
            raise InvalidRequest(
                f"the segmenter's target label {reply.target_label} has no pixels",
                field="SegmentReply.target_label",
            )
        return reply

    def target(self, request: m.PerceiveRequest, frame: Frame, clouds: list[ObjectCloud]) -> Target:
        """Which of the frame's objects is the target.

        Raises:
            ServiceUnavailable, VlmBadAnswer, ...: grounding "vlm" and no points could be had.
        """
        if self.world_ids:
            return Target(request.target_id, 1.0)
        if self.target_by == "vlm":
            obs = request.observation
            points = self.pointer.point(obs.rgb, request.target_description, request.episode_id)
            object_id, share = target_at(points, frame.labels, self.pointer.config.window_px)
            return Target(object_id, share)
        if frame.target is not None:
            return frame.target
        labels = frame.labels
        kept = [c for c in clouds if len(c.points_world) > 1]
        extents = {c.object_id: float(np.ptp(c.points_world, axis=0).max()) for c in kept}
        boxy = {c.object_id: boxiness(c.normals_world) for c in kept}
        found = ground(request.target_description, request.observation.rgb, labels, extents,
                       boxy, self.grounding)  # fmt: skip
        return Target(found.object_id, found.confidence)
