"""From boxes and masks to one label image: duplicates, order of painting, the target."""

from __future__ import annotations

import numpy as np
import pytest

from services.segmenter.compose import ComposeConfig, Detection, box_iou, compose, keep_boxes

CONFIG = ComposeConfig(min_pixels=20)


def _mask(x0: int, y0: int, x1: int, y1: int, shape: tuple[int, int] = (100, 100)) -> np.ndarray:
    out = np.zeros(shape, bool)
    out[y0:y1, x0:x1] = True
    return out


def test_box_iou():
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert box_iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 10, 10), (20, 20, 30, 30)) == 0.0


def test_the_target_box_wins_over_the_generic_box_of_its_object():
    generic = Detection((10, 10, 30, 30), 0.9)
    target = Detection((11, 10, 30, 31), 0.5, is_target=True)
    weaker_target = Detection((60, 60, 80, 80), 0.4, is_target=True)
    other = Detection((50, 10, 70, 30), 0.6)
    kept = keep_boxes([generic, other, target, weaker_target], CONFIG)
    assert kept == [target, other]  # one target box (the best), its object's duplicate gone


def test_a_small_object_in_front_keeps_its_pixels_and_background_is_dropped():
    big = _mask(10, 10, 60, 60)  # 2500 px
    small = _mask(20, 20, 30, 30)  # 100 px, inside the big one's box
    table = _mask(0, 0, 100, 100)  # the whole image: background
    speck = _mask(90, 90, 93, 93)  # 9 px
    dets = [Detection((10, 10, 60, 60), 0.8), Detection((20, 20, 30, 30), 0.7, True),
            Detection((0, 0, 100, 100), 0.9), Detection((90, 90, 93, 93), 0.6)]  # fmt: skip
    out = compose(np.stack([big, small, table, speck]), dets, CONFIG)
    assert out.labels.dtype == np.int32 and out.labels.shape == (100, 100)
    assert sorted(np.unique(out.labels)) == [0, 1, 2]  # big, small; no table, no speck
    assert (out.labels[small] == 2).all()  # painted over the big one
    assert (out.labels == 1).sum() == 2500 - 100
    assert out.scores == [0.8, 0.7]
    assert (out.target_label, out.target_score) == (2, 0.7)


def test_no_target_found_and_mismatched_inputs():
    out = compose(np.stack([_mask(0, 0, 10, 10)]), [Detection((0, 0, 10, 10), 0.5)], CONFIG)
    assert (out.target_label, out.target_score) == (0, 0.0)
    with pytest.raises(ValueError, match="detections"):
        compose(np.zeros((2, 5, 5), bool), [Detection((0, 0, 1, 1), 0.5)], CONFIG)
