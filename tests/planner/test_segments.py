"""Objects cut to their boxes give the whole image's centres, tops and outlines."""

from __future__ import annotations

import cv2
import numpy as np

from services.planner.segments import segments


def blobs(seed: int) -> np.ndarray:
    """A 60x80 label image: discs and bars (some on the border, some split in two), gaps in
    the ids, and negative labels that are no object."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((60, 80), np.int32)
    v, u = np.mgrid[:60, :80]
    for oid in (1, 3, 4, 9):
        cu, cv, r = rng.integers(0, 80), rng.integers(0, 60), rng.integers(3, 15)
        labels[(u - cu) ** 2 + (v - cv) ** 2 <= r * r] = oid
    labels[0:5, 30:50] = 7  # on the top border
    labels[40:60, 77:80] = 7  # and apart from it, on the right border
    labels[rng.random(labels.shape) < 0.01] = -1
    return labels


def test_segments_match_the_whole_image_per_object():
    for seed in range(6):
        labels = blobs(seed)
        found = segments(labels)
        ids = [int(i) for i in np.unique(labels) if i > 0]
        assert [s.object_id for s in found] == ids
        for seg in found:
            whole = labels == seg.object_id
            vs, us = np.nonzero(whole)
            assert seg.centre() == (int(us.mean()), int(vs.mean()))
            assert seg.top() == int(vs.min())
            assert int(seg.mask.sum()) == len(vs)  # the box holds every pixel
            want, _ = cv2.findContours(
                whole.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
            )
            got = seg.contours()
            assert len(got) == len(want)
            assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))


def test_an_image_without_objects_has_no_segments():
    assert segments(np.zeros((4, 5), np.int32)) == []
    assert segments(np.full((4, 5), -1, np.int32)) == []
