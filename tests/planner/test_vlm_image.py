"""The labelled image a VLM policy reads: every segment outlined and its id drawn."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from protocol.errors import InvalidRequest
from services.planner.labelled_image import labelled_image, labelled_png
from tests.planner.vlm_doubles import scene_image


def test_ids_are_drawn_in_white_at_each_segment():
    """Each segment's centre holds white text pixels (its id) on the unchanged grey image,
    and its outline is drawn; background far from any segment is untouched."""
    rgb, labels = scene_image((1, 2, 3, 4, 9))
    out = labelled_image(rgb, labels)
    for oid in (1, 2, 3, 4, 9):
        vs, us = np.nonzero(labels == oid)
        v, u = int(vs.mean()), int(us.mean())
        patch = out[v - 8 : v + 8, u - 10 : u + 14]
        assert (patch == 255).all(axis=2).sum() >= 5, oid  # white glyph strokes
        border = out[vs.min(), us.min() : us.max() + 1]
        assert (border != 90).any(axis=1).mean() > 0.8, oid  # the outline
    assert (out[0:10, 190:200] == 90).all()  # no tint, no title bar


def test_drawn_text_is_the_id():
    """The text at a segment is its id: it matches the id drawn the same way, not another."""
    rgb, labels = scene_image((7,))
    out = labelled_image(rgb, labels)
    rendered = {}
    for text in ("7", "1", "T7"):
        ref = np.full_like(rgb, 90)
        vs, us = np.nonzero(labels == 7)
        org = (int(us.mean()) - 8, int(vs.mean()) + 6)
        cv2.putText(ref, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        rendered[text] = (ref == 255).all(axis=2)
    white = (out == 255).all(axis=2)
    assert (white == rendered["7"]).mean() > (white == rendered["1"]).mean()
    assert np.array_equal(white & rendered["7"], rendered["7"])
    assert not np.array_equal(white, rendered["T7"])


def test_png_round_trips_and_sizes_are_checked():
    """The PNG decodes to the labelled image; mismatched sizes are refused."""
    rgb, labels = scene_image()
    png = labelled_png(rgb, labels)
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR),
                           cv2.COLOR_BGR2RGB)  # fmt: skip
    assert np.array_equal(decoded, labelled_image(rgb, labels))
    with pytest.raises(InvalidRequest, match="same size"):
        labelled_image(rgb, labels[:-1])
