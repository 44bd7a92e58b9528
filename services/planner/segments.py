"""The objects of a label image, each cut to its own box: what the pictures draw per object.

A picture tints, outlines and labels every object. Comparing the whole label image with each
id costs one full-image pass per object (16 objects: 16 passes over 307,200 pixels); the
boxes of all objects come from one pass (`scipy.ndimage.find_objects`), and each object's
work then runs on its box alone. The box is grown by one pixel so that an outline traced
in it (`contours`) is the one traced in the whole image, and `centre` / `top` give the
whole image's values to the bit (`tests/planner/test_segments.py`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class Segment:
    """One object of a label image.

    Attributes:
        object_id: its label (> 0).
        rows, cols: its bounding box grown by one pixel, clipped to the image.
        mask: (rows, cols) whether each pixel of the box is the object's.
    """

    object_id: int
    rows: slice
    cols: slice
    mask: np.ndarray

    @property
    def box(self) -> tuple[slice, slice]:
        """The box as an index of the whole image."""
        return self.rows, self.cols

    def centre(self) -> tuple[int, int]:
        """(u, v) [px]: the mean column and row of its pixels, truncated, as
        ``int(np.mean(...))`` of their indices in the whole image."""
        vs, us = np.nonzero(self.mask)
        n = len(vs)
        # Integer sums are exact; one correctly rounded division, as numpy's mean does.
        u = (int(us.sum()) + n * self.cols.start) / n
        v = (int(vs.sum()) + n * self.rows.start) / n
        return int(u), int(v)

    def top(self) -> int:
        """The first image row [px] holding one of its pixels."""
        return int(np.nonzero(self.mask.any(axis=1))[0][0]) + self.rows.start

    def contours(self) -> Sequence[Any]:
        """Its outer outlines in image coordinates (`cv2.findContours`, RETR_EXTERNAL,
        CHAIN_APPROX_SIMPLE)."""
        found, _ = cv2.findContours(
            self.mask.astype(np.uint8),
            cv2.RETR_EXTERNAL,
            cv2.CHAIN_APPROX_SIMPLE,
            offset=(self.cols.start, self.rows.start),
        )
        return found


def segments(labels: np.ndarray) -> list[Segment]:
    """Every object (label > 0) of the HxW integer `labels`, by ascending id."""
    h, w = labels.shape
    positive = np.where(labels > 0, labels, 0).astype(np.intp, copy=False)
    out = []
    for k, box in enumerate(ndimage.find_objects(positive)):
        if box is None:
            continue
        rows = slice(max(box[0].start - 1, 0), min(box[0].stop + 1, h))
        cols = slice(max(box[1].start - 1, 0), min(box[1].stop + 1, w))
        out.append(Segment(k + 1, rows, cols, labels[rows, cols] == k + 1))
    return out
