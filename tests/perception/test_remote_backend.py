"""Perception's `remote` backend against a segmenter double: the labels it gets back are
checked against the image, tracked over the episode, and the target mapped to its id."""

from __future__ import annotations

import numpy as np
import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.errors import InvalidRequest, ServiceUnavailable
from services.perception.segmentation import Segmenter

H, W = 40, 60


class SegmenterReplyingForTests:
    """Answers every segment call with the reply it was given, and notes the calls."""

    def __init__(self, reply: m.SegmentReply) -> None:
        self.reply = reply
        self.calls: list[tuple[str, m.SegmentRequest, float]] = []

    def call(self, key: str, request: m.SegmentRequest, reply_type: type, timeout_s: float):
        assert reply_type is m.SegmentReply
        self.calls.append((key, request, timeout_s))
        return self.reply


def _request(episode: str = "e") -> m.PerceiveRequest:
    K_px = np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])
    obs = m.Observation(
        stamp_s=0.0, rgb=np.zeros((H, W, 3), np.uint8), depth_m=np.ones((H, W), np.float32),
        segmentation=np.zeros((H, W), np.int32),
        camera=m.CameraInfo(K=K_px, T_world_camera=np.eye(4), width_px=W, height_px=H),
        arm_q_rad=np.zeros(7), gripper_width_m=0.08,
    )  # fmt: skip
    return m.PerceiveRequest(observation=obs, target_id=0, episode_id=episode,
                             target_description="the red box")  # fmt: skip


def _reply(labels: np.ndarray, target: int, n: int | None = None) -> m.SegmentReply:
    n = int(labels.max()) if n is None else n
    return m.SegmentReply(labels=labels, scores=[0.5] * n, target_label=target,
                          target_score=0.8 if target else 0.0, model="double")  # fmt: skip


def _two_blocks() -> np.ndarray:
    labels = np.zeros((H, W), np.int32)
    labels[5:15, 5:15] = 1
    labels[20:30, 30:45] = 2
    return labels


def test_the_segmenters_labels_are_tracked_and_the_target_is_its_segment():
    double = SegmenterReplyingForTests(_reply(_two_blocks(), target=2))
    seg = Segmenter("remote")
    seg.connect(double, "cellx")
    frame = seg.frame(_request())
    key, sent, budget = double.calls[0]
    assert key == K.Keys("cellx").endpoint(K.SEGMENTER, K.SEGMENT)
    assert sent.target_description == "the red box" and 0 < budget <= 15.0
    assert frame.target is not None and frame.target.confidence == 0.8
    target_pixels = frame.labels[20:30, 30:45]
    assert (target_pixels == frame.target.object_id).all()
    # the next frame numbers the segments the other way round: the ids stay the objects'
    swapped = _two_blocks()
    swapped[swapped > 0] = 3 - swapped[swapped > 0]
    double.reply = _reply(swapped, target=1)
    again = seg.frame(_request())
    assert np.array_equal(again.labels, frame.labels)
    assert again.target == frame.target
    assert not seg.world_ids and "remote" in seg.describe()


def test_target_not_found_is_id_zero():
    seg = Segmenter("remote")
    seg.connect(SegmenterReplyingForTests(_reply(_two_blocks(), target=0)), "c")
    frame = seg.frame(_request())
    assert frame.target is not None and (frame.target.object_id, frame.target.confidence) == (0, 0)


@pytest.mark.parametrize(
    ("reply", "match"),
    [
        (_reply(np.zeros((H, W + 1), np.int32), 0), "do not fit"),  # another size
        (_reply(_two_blocks(), 0, n=1), "do not fit"),  # a label past its scores
        (_reply(_two_blocks(), 3, n=3), "has no pixels"),  # a target without pixels
        (_reply(-_two_blocks(), 0), "do not fit"),  # negative labels
        (_reply(_two_blocks(), 0, n=5000), "at most"),  # absurdly many objects
    ],
)
def test_a_reply_that_does_not_fit_the_image_is_refused(reply, match):
    seg = Segmenter("remote")
    seg.connect(SegmenterReplyingForTests(reply), "c")
    with pytest.raises(InvalidRequest, match=match):
        seg.frame(_request())


def test_without_the_bus_there_is_no_segmenter():
    with pytest.raises(ServiceUnavailable, match="segmenter"):
        Segmenter("remote").frame(_request())
