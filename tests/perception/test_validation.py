"""Perception refuses unusable frames with InvalidRequest naming the field, and keeps serving."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from protocol import codec
from protocol import messages as m
from protocol.errors import InvalidRequest
from services.perception.service import MAX_INSTANCE_ID, PerceptionService
from tests.perception.test_service import frame


def _with_K(obs: m.Observation, fx: float, fy: float) -> m.Observation:
    K = obs.camera.K.copy()
    K[0, 0], K[1, 1] = fx, fy
    return dataclasses.replace(obs, camera=dataclasses.replace(obs.camera, K=K))


def _depth(obs: m.Observation, value: float) -> m.Observation:
    depth = obs.depth_m.copy()
    depth[3, 4] = value
    return dataclasses.replace(obs, depth_m=depth)


def _empty(obs: m.Observation) -> m.Observation:
    return dataclasses.replace(
        obs, rgb=np.zeros((0, 0, 3), np.uint8), depth_m=np.zeros((0, 0), np.float32),
        segmentation=np.zeros((0, 0), np.int32),
    )  # fmt: skip


OK = frame(200)
BAD = {
    "zero fx": (_with_K(OK, 0.0, 500.0), "observation.camera.K"),
    "zero fy": (_with_K(OK, 500.0, 0.0), "observation.camera.K"),
    "negative fx": (_with_K(OK, -500.0, 500.0), "observation.camera.K"),
    "nan fx": (_with_K(OK, float("nan"), 500.0), "observation.camera.K"),
    "inf fy": (_with_K(OK, 500.0, float("inf")), "observation.camera.K"),
    "0x0 image": (_empty(OK), "observation.rgb"),
    "negative depth": (_depth(OK, -0.1), "observation.depth_m"),
    "nan depth": (_depth(OK, float("nan")), "observation.depth_m"),
    "depth size": (
        dataclasses.replace(OK, depth_m=np.full((48, 63), 0.9, np.float32)),
        "observation.depth_m",
    ),
    "segmentation size": (
        dataclasses.replace(OK, segmentation=np.zeros((47, 64), np.int32)),
        "observation.segmentation",
    ),
    "huge instance id": (
        dataclasses.replace(OK, segmentation=np.full((48, 64), MAX_INSTANCE_ID + 1, np.int32)),
        "observation.segmentation",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_an_unusable_frame_is_an_invalid_request_naming_the_field(case):
    """Each bad frame, called directly, raises InvalidRequest with the offending field."""
    obs, field = BAD[case]
    with pytest.raises(InvalidRequest) as err:
        PerceptionService().perceive(m.PerceiveRequest(observation=obs, target_id=1))
    assert err.value.evidence["field"] == field


def test_zero_depth_means_no_return_and_is_accepted():
    """Depth 0 (no return) is valid: the frame is processed."""
    state = PerceptionService().perceive(
        m.PerceiveRequest(observation=_depth(OK, 0.0), target_id=1)
    )
    assert [o.object_id for o in state.objects] == [1, 2]


def test_the_service_keeps_serving_after_refusals_over_the_codec():
    """Bad frames that decode (finite values) are refused by the handler; a good one then works."""
    svc = PerceptionService()

    def call(obs: m.Observation) -> m.SceneState:
        wire = codec.encode(m.PerceiveRequest(observation=obs, target_id=1, episode_id="e"))
        return svc.perceive(codec.decode(wire, m.PerceiveRequest))

    for case in ["zero fx", "0x0 image", "negative depth", "depth size", "segmentation size"]:
        with pytest.raises(InvalidRequest):
            call(BAD[case][0])
    state = call(OK)
    assert [o.object_id for o in state.objects] == [1, 2] and state.target_visible
