"""From detector boxes and their masks to one label image (no learned models here).

Grounding DINO gives boxes with scores for a prompt ("object", and the target's words);
SAM 2 turns each kept box into a mask. `keep_boxes` removes duplicate boxes (the target's
box first, so that its object keeps the target's score), and `compose` paints the masks
into one HxW label image: larger masks first, so that a small object in front of a large
one keeps its pixels; a mask that is mostly image (the table, the floor) or that keeps too
few pixels is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One box of the detector.

    Attributes:
        box_xyxy: (x0, y0, x1, y1) [px], x0 < x1 and y0 < y1.
        score: 0..1.
        is_target: found by the target's description (not by the generic object prompt).
    """

    box_xyxy: tuple[float, float, float, float]
    score: float
    is_target: bool = False


@dataclass(frozen=True)
class ComposeConfig:
    """How boxes and masks become labels.

    Attributes:
        box_iou_max: two boxes overlapping more than this (intersection over union) are
            one object.
        min_pixels: a mask keeping fewer visible pixels is dropped [px].
        max_area_fraction: a mask covering more of the image than this is background.
        max_objects: at most this many boxes are kept (the best scores).
    """

    box_iou_max: float = 0.7
    min_pixels: int = 30
    max_area_fraction: float = 0.3
    max_objects: int = 40


@dataclass(frozen=True)
class Composed:
    """The label image of one frame.

    Attributes:
        labels: HxW int32, 1..n (0 = none).
        scores: score of label i+1 at index i.
        target_label: the target's label (0 = not found).
        target_score: the detector's score for the target's words (0 = not found).
    """

    labels: np.ndarray
    scores: list[float]
    target_label: int
    target_score: float


def box_iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Intersection over union of two (x0, y0, x1, y1) boxes."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def keep_boxes(detections: list[Detection], config: ComposeConfig) -> list[Detection]:
    """Greedy non-maximum suppression: the best target box first, then by score.

    A generic box that overlaps the kept target box is the target's object and is dropped;
    only the best target box is kept (the description names one object).
    """
    targets = sorted((d for d in detections if d.is_target), key=lambda d: -d.score)[:1]
    others = sorted((d for d in detections if not d.is_target), key=lambda d: -d.score)
    kept: list[Detection] = []
    for d in [*targets, *others]:
        if len(kept) >= config.max_objects:
            break
        if all(box_iou(d.box_xyxy, k.box_xyxy) <= config.box_iou_max for k in kept):
            kept.append(d)
    return kept


def compose(masks: np.ndarray, detections: list[Detection], config: ComposeConfig) -> Composed:
    """Paint the masks of `detections` (same order) into one label image.

    Args:
        masks: NxHxW bool, one mask per detection.
        detections: the kept boxes (`keep_boxes`).
        config: thresholds.

    Raises:
        ValueError: masks and detections differ in number, or masks are not NxHxW.
    """
    if masks.ndim != 3 or len(masks) != len(detections):
        raise ValueError(f"{len(detections)} detections need Nx H x W masks, got {masks.shape}")
    h, w = masks.shape[1:]
    areas = masks.reshape(len(masks), -1).sum(axis=1)
    painted = np.zeros((h, w), np.int32)
    for i in np.argsort(-areas, kind="stable"):  # large first: small objects stay on top
        if areas[i] <= config.max_area_fraction * h * w:
            painted[masks[i]] = i + 1
    counts = np.bincount(painted.ravel(), minlength=len(masks) + 1)
    labels = np.zeros((h, w), np.int32)
    scores: list[float] = []
    target_label, target_score = 0, 0.0
    for i, d in enumerate(detections):
        if counts[i + 1] < config.min_pixels:
            continue
        scores.append(float(d.score))
        labels[painted == i + 1] = len(scores)
        if d.is_target:
            target_label, target_score = len(scores), float(d.score)
    return Composed(labels, scores, target_label, target_score)
