"""The grasp service refuses a negative seed and empty segments, then keeps serving."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from protocol import codec
from protocol import messages as m
from protocol.errors import InvalidRequest
from services.grasp.service import GraspService
from tests.grasp.conftest import box_cloud
from tests.protocol.samples import scene_state


def _segment(oid: int, points: np.ndarray, normals: np.ndarray) -> m.ObjectSegment:
    return m.ObjectSegment(
        object_id=oid, pixel_count=max(len(points), 1), bbox_px=(0, 0, 1, 1),
        points_world=points.astype(np.float32), normals_world=normals.astype(np.float32),
        centroid_world=(0.55, 0.0, 0.03),
    )  # fmt: skip


def _request(objects: list[m.ObjectSegment], seed: int = 0) -> m.GraspRequest:
    scene = dataclasses.replace(scene_state(), objects=objects, occlusion=None)
    request = m.GraspRequest(scene=scene, table_z_m=0.0, seed=seed)
    return codec.decode(codec.encode(request), m.GraspRequest)  # as the bus delivers it


BOX = _segment(1, *box_cloud((0.04, 0.04, 0.06), (0.55, 0.0, 0.03), n=400))
EMPTY = _segment(2, np.zeros((0, 3)), np.zeros((0, 3)))


def test_negative_seed_and_empty_segment_are_invalid_requests_then_it_still_plans():
    """seed -1 and a segment without points name their field; a good request then plans."""
    svc = GraspService()
    with pytest.raises(InvalidRequest) as err:
        svc.plan(_request([BOX], seed=-1))
    assert err.value.evidence["field"] == "seed"
    with pytest.raises(InvalidRequest) as err:
        svc.plan(_request([BOX, EMPTY]))
    assert err.value.evidence["field"] == "scene.objects[1].points_world"
    plan = svc.plan(_request([BOX], seed=2**40))  # any seed >= 0 is taken as it is
    assert [o.object_id for o in plan.objects] == [1] and plan.objects[0].n_candidates > 0
