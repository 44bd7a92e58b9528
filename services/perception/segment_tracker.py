"""Stable instance ids across the frames of an episode, for segments without identities.

A segmentation backend numbers its segments afresh in every frame; the planners need the
same object to keep its id from step to step. `Tracker` matches each frame's segments to
the previous frame's by mask overlap and by the distance of their 3D centroids (an object
that moved a little still overlaps or stays close), with the Hungarian method
(`scipy.optimize.linear_sum_assignment`). A segment that matches nothing is a new object
and gets the next unused id; a track that matches nothing has left and its id is never
given out again.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from protocol.errors import InvalidRequest
from services.perception.pointcloud import backproject


@dataclass(frozen=True)
class TrackerConfig:
    """When a segment of this frame is an object of the last one.

    Attributes:
        min_iou: masks overlapping at least this much (intersection over union) match [-].
        max_shift_m: centroids at most this far apart match, whatever the overlap [m].
    """

    min_iou: float = 0.3
    max_shift_m: float = 0.03

    def __post_init__(self) -> None:
        if not 0 < self.min_iou <= 1 or self.max_shift_m < 0:
            raise InvalidRequest("TrackerConfig values out of range", config=repr(self))


def centroids_world(
    labels: np.ndarray, depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray
) -> np.ndarray:
    """(max label + 1)x3 mean world point of each label's pixels with depth [m]; NaN if none."""
    n = int(labels.max()) + 1
    ok = (labels > 0) & (depth_m > 0) & np.isfinite(depth_m)
    pts = backproject(np.where(ok, depth_m, 0.0), K)[ok]
    idx = labels[ok]
    count = np.bincount(idx, minlength=n).astype(np.float64)
    sums = np.stack([np.bincount(idx, weights=pts[:, k], minlength=n) for k in range(3)], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cam = sums / count[:, None]
    return cam @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]


class Tracker:
    """Keeps one id per object over an episode's frames; `reset` starts a new episode.

    Args:
        config: matching thresholds.
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self.reset()

    def reset(self) -> None:
        """Forget every track; ids start again from 1."""
        self._next_id = 1
        self._labels: np.ndarray | None = None  # last frame, in track ids
        self._centroids: dict[int, np.ndarray] = {}

    def update(
        self, labels: np.ndarray, depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray
    ) -> np.ndarray:
        """This frame's labels renumbered with the episode's ids.

        Args:
            labels: HxW int32 segments of this frame (0 = none), in any numbering.
            depth_m: HxW depth of the frame [m], for the segments' centroids.
            K: 3x3 intrinsics [px].
            T_world_camera: 4x4 camera pose in the world [m].

        Returns:
            HxW int32 labels: a matched segment carries its track's id, a new one the next
            unused id.

        Raises:
            InvalidRequest: labels and depth differ in size, or the size changed.
        """
        if labels.shape != depth_m.shape or (
            self._labels is not None and self._labels.shape != labels.shape
        ):
            raise InvalidRequest(
                "labels, depth and the last frame must be the same size",
                labels_shape=labels.shape, depth_shape=depth_m.shape,
            )  # fmt: skip
        segments = np.unique(labels[labels > 0])
        cent = centroids_world(labels, depth_m, K, T_world_camera)
        assigned = self._match(labels, segments, cent)
        remap = np.zeros(int(labels.max()) + 1, np.int32)
        for seg in segments:
            if int(seg) not in assigned:
                assigned[int(seg)] = self._next_id
                self._next_id += 1
            remap[seg] = assigned[int(seg)]
        out = remap[labels]
        self._labels = out
        self._centroids = {assigned[int(s)]: cent[s] for s in segments}
        return out

    def _match(self, labels: np.ndarray, segments: np.ndarray, cent: np.ndarray) -> dict[int, int]:
        """Segment -> track id for the pairs the Hungarian method accepts."""
        if self._labels is None or not self._centroids or len(segments) == 0:
            return {}
        tracks = np.array(sorted(self._centroids), np.int64)
        prev_idx = np.searchsorted(tracks, self._labels)  # only read where _labels > 0
        cur_idx = np.searchsorted(segments, labels)
        both = (self._labels > 0) & (labels > 0)
        inter = np.zeros((len(tracks), len(segments)))
        np.add.at(inter, (prev_idx[both], cur_idx[both]), 1)
        prev_px = np.bincount(prev_idx[self._labels > 0], minlength=len(tracks))
        cur_px = np.bincount(cur_idx[labels > 0], minlength=len(segments))
        iou = inter / (prev_px[:, None] + cur_px[None, :] - inter)
        prev_c = np.stack([self._centroids[int(t)] for t in tracks])
        dist = np.linalg.norm(prev_c[:, None, :] - cent[segments][None, :, :], axis=2)
        dist = np.where(np.isfinite(dist), dist, np.inf)
        c = self.config
        close = dist <= c.max_shift_m
        allowed = (iou >= c.min_iou) | close
        closeness = np.where(close, 1.0 - dist / max(c.max_shift_m, 1e-9), 0.0)
        score = np.where(allowed, iou + closeness, -1.0)
        rows, cols = linear_sum_assignment(-score)
        return {int(segments[j]): int(tracks[i]) for i, j in zip(rows, cols, strict=True)
                if allowed[i, j]}  # fmt: skip
