"""Perception's own segments named by the simulator's objects (privileged; the ORACLE's).

With a segmentation of perception's own (classical, remote) the select request names
segments, not the simulator's objects. The ORACLE plans on the true objects, so it names
each segment by the object under most of its pixels in the simulator's segmentation of the
same frame, and answers back with the segment of the object it chose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.errors import InvalidRequest


@dataclass(frozen=True)
class SegmentTruth:
    """Which true object each segment shows.

    Attributes:
        object_of: segment id -> the simulator's object id under most of its pixels
            (segments over background only are left out).
        overlap_px: segment id -> those pixels.
    """

    object_of: dict[int, int]
    overlap_px: dict[int, int]

    @classmethod
    def of(cls, labels: np.ndarray, truth: np.ndarray) -> SegmentTruth:
        """Match a label image (segment ids, 0 = none) to the simulator's segmentation of
        the same frame (object ids, 0 = none).

        Raises:
            InvalidRequest: the two images differ in shape.
        """
        if labels.shape != truth.shape:
            raise InvalidRequest(
                "the label image and the simulator's segmentation differ in shape",
                labels=list(labels.shape),
                truth=list(truth.shape),
            )
        both = (labels > 0) & (truth > 0)
        seg, obj = labels[both].astype(np.int64), truth[both].astype(np.int64)
        span = int(obj.max()) + 1 if obj.size else 1
        pairs, counts = np.unique(seg * span + obj, return_counts=True)
        object_of: dict[int, int] = {}
        overlap: dict[int, int] = {}
        # Ascending pairs: a later pair of the same segment wins only with more pixels,
        # so ties go to the lower object id.
        for pair, count in zip(pairs.tolist(), counts.tolist(), strict=True):
            s, o = divmod(pair, span)
            if count > overlap.get(s, 0):
                object_of[s], overlap[s] = o, count
        return cls(object_of, overlap)

    def segment_of(self, object_id: int, among: list[int]) -> int | None:
        """The segment of `among` that shows most of object `object_id`, or None."""
        shown = [s for s in among if self.object_of.get(s) == object_id]
        return max(shown, key=lambda s: (self.overlap_px[s], -s)) if shown else None
