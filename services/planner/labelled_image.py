"""The labelled image a VLM policy reads: the camera image, each segment outlined, its id drawn.

Unlike a step picture (`overlay.annotate` with its defaults) it has no tint, title or
chosen-object highlight, and the target carries its plain id like every other object, so
the model sees the scene as it is and names objects by the ids of the `SelectRequest`.
"""

from __future__ import annotations

import numpy as np

from protocol.errors import InvalidRequest
from services.planner.overlay import annotate, png_bytes

NO_TARGET = -1  # no object is drawn with the target's "T" prefix


def labelled_image(rgb: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """HxWx3 uint8 RGB image with every labelled segment outlined and its id drawn.

    Args:
        rgb: HxWx3 uint8 camera image.
        labels: HxW integer label image (0 = background), the segmentation.

    Raises:
        InvalidRequest: the image and the labels differ in size or `rgb` is not HxWx3.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or labels.shape != rgb.shape[:2]:
        raise InvalidRequest(
            "labelled image needs an HxWx3 image and HxW labels of the same size",
            rgb_shape=list(rgb.shape),
            labels_shape=list(labels.shape),
        )
    return annotate(rgb, labels, target_id=NO_TARGET, alpha=0.0)


def labelled_png(rgb: np.ndarray, labels: np.ndarray) -> bytes:
    """`labelled_image` PNG-encoded, as `SelectRequest.labelled_png` carries it."""
    return png_bytes(labelled_image(rgb, labels))
