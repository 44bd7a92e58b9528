"""The segmentation label image as `SelectRequest.labels_png` carries it: a 16-bit PNG.

PNG is lossless, so every pixel keeps its object id (0 = background); 16 bits hold ids up
to 65535. The executive encodes it for the policies that map pixels to objects (HUMAN's
clicks), the console decodes it to look a clicked pixel up.
"""

from __future__ import annotations

import cv2
import numpy as np

from protocol.errors import InvalidRequest

MAX_ID = 65535  # largest object id a 16-bit PNG holds


def encode_labels(labels: np.ndarray) -> bytes:
    """HxW integer label image -> 16-bit greyscale PNG bytes.

    Raises:
        InvalidRequest: `labels` is not 2-D or holds an id outside 0..65535.
    """
    if labels.ndim != 2 or labels.size == 0:
        raise InvalidRequest("labels must be a non-empty HxW image", shape=list(labels.shape))
    if int(labels.min()) < 0 or int(labels.max()) > MAX_ID:
        raise InvalidRequest(
            f"label ids must lie in 0..{MAX_ID} for a 16-bit PNG",
            min=int(labels.min()),
            max=int(labels.max()),
        )
    ok, buf = cv2.imencode(".png", labels.astype(np.uint16))
    if not ok:
        raise InvalidRequest("OpenCV could not encode the label image", shape=list(labels.shape))
    return buf.tobytes()


def decode_labels(png: bytes) -> np.ndarray:
    """16-bit PNG bytes (from `encode_labels`) -> HxW uint16 label image.

    Raises:
        InvalidRequest: the bytes are not a single-channel PNG.
    """
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED) if png else None
    if img is None or img.ndim != 2:
        raise InvalidRequest("not a single-channel label PNG", size_bytes=len(png))
    return img.astype(np.uint16, copy=False)
