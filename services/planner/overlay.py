"""The camera image with the segmentation overlaid and object ids drawn, and PNG encoding.

The labelled image a VLM reads is drawn here (`labelled_image.py`); the step picture of the
executive, which also explains the decision, is `step_picture.py`.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.planner.segments import segments


def colour(object_id: int) -> tuple[int, int, int]:
    """The tint (RGB) of an object, the same in every picture."""
    rng = np.random.default_rng(object_id * 7919)
    r, g, b = (int(c) for c in rng.integers(60, 255, 3))
    return r, g, b


def annotate(
    rgb: np.ndarray,
    labels: np.ndarray,
    target_id: int,
    chosen_id: int = 0,
    title: str = "",
    alpha: float = 0.45,
) -> np.ndarray:
    """RGB image with each instance tinted, outlined and labelled with its id.

    The target is labelled ``T<id>``; the chosen object gets a thick white outline.
    """
    out = rgb.astype(np.float32)  # a copy
    found = segments(labels)
    for seg in found:
        box = out[seg.box]
        tint = alpha * np.array(colour(seg.object_id), np.float32)
        box[seg.mask] = (1 - alpha) * box[seg.mask] + tint
    img = np.ascontiguousarray(out.clip(0, 255).astype(np.uint8))
    for seg in found:
        oid = seg.object_id
        thick = 3 if oid == chosen_id else 1
        rgb_line = (255, 255, 255) if oid == chosen_id else colour(oid)
        cv2.drawContours(img, seg.contours(), -1, rgb_line, thick)
        u, v = seg.centre()
        text = f"T{oid}" if oid == target_id else str(oid)
        org = (u - 8, v + 6)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 4, cv2.LINE_AA)
        cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
    if title:
        cv2.rectangle(img, (0, 0), (img.shape[1], 26), (0, 0, 0), -1)
        cv2.putText(img, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1)
    return img


def png_bytes(rgb: np.ndarray) -> bytes:
    """PNG encoding of an RGB uint8 image."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()
