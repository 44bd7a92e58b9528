"""Segmentation messages: the GPU server's learned segmentation (Grounding DINO + SAM 2)."""

from __future__ import annotations

import numpy as np

from protocol.codec import array, message


@message("torc.SegmentRequest")
class SegmentRequest:
    """Split one colour image into object instances and find the described target among them.

    Attributes:
        rgb: HxWx3 colour image, uint8.
        target_description: the target's words ("the small red mug"); "" = objects only.
    """

    rgb: np.ndarray = array("|u1", (None, None, 3))
    target_description: str = ""


@message("torc.SegmentReply")
class SegmentReply:
    """The instances of one image and which of them is the target.

    Attributes:
        labels: HxW int32 instance labels, 1..n for the n objects found (0 = none).
        scores: the detector's score of label i+1 at index i, 0..1.
        target_label: the label of the segment matching the description (0 = not found).
        target_score: the detector's score for the description on that segment, 0..1 (0
            when not found).
        model: the models that answered (names and where their weights came from).
    """

    labels: np.ndarray = array("<i4", (None, None))
    scores: list[float]
    target_label: int
    target_score: float
    model: str
