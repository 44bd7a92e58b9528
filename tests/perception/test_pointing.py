"""The target by VLM pointing: points read from the Robotics-ER answer, the segment under
them, and the whole path perception -> VLM gateway -> a fake Gemini and back, each service
its own process, on a rendered scene whose target is known."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ConfigError, VlmBadAnswer
from protocol.router import Router
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import Supervisor
from services.perception.backends import perception_flags
from services.perception.pointing import SCHEMA, parse_points, target_at
from services.perception.segmentation import Frame, Segmenter
from services.sim.scene import save_scene
from services.sim.service import SimConfig, SimService
from tests.conftest import free_port
from tests.perception.test_segment_classical import _scene
from tests.vlm_gateway.fakes import FakeGemini

NS = "pointing"
RED_CYLINDER = 4  # in `_scene`


def test_points_are_read_as_robotics_er_writes_them():
    text = json.dumps({"points": [{"point": [500, 250], "label": "mug"}, {"point": [1000, 0]}]})
    assert parse_points(text, 640, 480) == [(160, 240), (0, 479)]  # [y, x] in 0-1000
    assert parse_points('{"points": []}', 640, 480) == []
    with pytest.raises(VlmBadAnswer, match="not a list of points"):
        parse_points('{"points": [{"point": [1]}]}', 640, 480)


def test_the_segment_most_points_fall_on_is_the_target():
    labels = np.zeros((20, 20), np.int32)
    labels[0:10, 0:10] = 1
    labels[10:20, 10:20] = 2
    assert target_at([(15, 15), (12, 18), (2, 2)], labels, 1) == (2, pytest.approx(2 / 3))
    assert target_at([(11, 9)], labels, 2) in ((1, 1.0), (2, 1.0))  # near both: a segment
    assert target_at([(15, 3)], labels, 1) == (0, 0.0)  # on no segment: not visible
    assert target_at([], labels, 1) == (0, 0.0)


class GatewayPointingForTests:
    """Answers every VLM request with one point, and keeps the requests."""

    def __init__(self, answer: str) -> None:
        self.answer = answer
        self.requests: list[m.VlmRequest] = []

    def call(self, key: str, request: m.VlmRequest, reply_type: type, timeout_s: float):
        self.requests.append(request)
        return m.VlmReply(text=self.answer, json=self.answer, backend="double", model="er",
                          cached=False, input_tokens=1, output_tokens=1, latency_s=0.1,
                          provider_latency_s=0.1, cost_usd=0.0)  # fmt: skip


def test_vlm_grounding_asks_with_the_image_and_takes_the_segment_under_the_point():
    labels = np.zeros((40, 60), np.int32)
    labels[10:30, 30:50] = 7
    double = GatewayPointingForTests('{"points": [{"point": [500, 666]}]}')  # (x 40, y 20)
    seg = Segmenter("classical", target_by="vlm")
    seg.connect(double, "c")
    obs = m.Observation(
        stamp_s=0.0, rgb=np.zeros((40, 60, 3), np.uint8), depth_m=np.ones((40, 60), np.float32),
        segmentation=np.zeros((40, 60), np.int32),
        camera=m.CameraInfo(K=np.eye(3), T_world_camera=np.eye(4), width_px=60, height_px=40),
        arm_q_rad=np.zeros(7), gripper_width_m=0.0,
    )  # fmt: skip
    request = m.PerceiveRequest(observation=obs, target_id=0, episode_id="e",
                                target_description="the red mug")  # fmt: skip
    target = seg.target(request, Frame(labels), [])
    assert (target.object_id, target.confidence) == (7, 1.0)
    asked = double.requests[0]
    assert "the red mug" in asked.user and asked.response_schema == SCHEMA
    assert asked.images[0].data.startswith(b"\x89PNG") and asked.episode_id == "e"
    assert "VLM points" in seg.describe()


def test_vlm_grounding_needs_perceptions_own_segmentation():
    import argparse

    with pytest.raises(ConfigError, match="--grounding vlm needs --segmentation"):
        perception_flags(argparse.Namespace(segmentation="gt", grounding="vlm"))
    flags = perception_flags(argparse.Namespace(segmentation="classical", grounding="vlm"))
    assert flags == ("--segmentation", "classical", "--grounding", "vlm")


@pytest.fixture(scope="module")
def frame(tmp_path_factory) -> tuple[m.Observation, float]:
    """The known scene's first frame, without the simulator's segmentation, and its truth."""
    path = Path(tmp_path_factory.mktemp("scene")) / "known.json"
    save_scene(_scene(), path)
    sim = SimService(SimConfig(scene=str(path)))
    obs = sim.observe(m.ObserveRequest())
    table_z = sim.episode_info(m.EpisodeInfoRequest()).table_z_m
    sim.close()
    return obs, table_z


@pytest.mark.slow
def test_perception_points_through_the_gateway_at_the_described_object(frame, tmp_path):
    obs, table_z = frame
    inside = cv2.distanceTransform(
        (obs.segmentation == RED_CYLINDER).astype(np.uint8), cv2.DIST_L2, 3
    )
    y, x = np.unravel_index(int(np.argmax(inside)), inside.shape)  # deep inside the cylinder
    h, w = obs.segmentation.shape
    fake = FakeGemini(answer=json.dumps({"points": [{"point": [y / h * 1000, x / w * 1000]}]}))
    router = Router(free_port())
    gateway = ServiceSpec(K.VLM, "services.vlm_gateway", args=(
        "--vlm-backend", "gemini", "--vlm-base-url", fake.base_url,
        "--vlm-cache", str(tmp_path / "cache")))  # fmt: skip
    flags = ("--segmentation", "classical", "--grounding", "vlm")
    perception = ServiceSpec(K.PERCEPTION, "services.perception", args=flags)
    sup = Supervisor(Manifest((gateway, perception), name="pointing"), router.endpoint, NS,
                     tmp_path / "logs", {"GEMINI_API_KEY": "test-key"})  # fmt: skip
    key = K.Keys(NS).endpoint(K.PERCEPTION, K.PERCEIVE)
    blind = dataclasses.replace(obs, segmentation=np.zeros_like(obs.segmentation))
    request = m.PerceiveRequest(
        observation=blind, target_id=999, episode_id="p",
        target_description="the red cylinder", table_z_m=table_z,
    )  # fmt: skip
    try:
        with sup:
            sup.wait_ready(90.0)
            with Bus.connect(router.endpoint, "pointtest") as bus:
                scene = bus.call(key, request, m.SceneState, 60.0)
                fake.answer = "I think it is the blue one"  # not JSON (a new question: no cache)
                other = dataclasses.replace(request, target_description="the blue box")
                with pytest.raises(VlmBadAnswer):
                    bus.call(key, other, m.SceneState, 60.0)
    finally:
        router.close()
        fake.close()
    assert not scene.world_ids and scene.target_visible and scene.target_confidence == 1.0
    truth = np.bincount(obs.segmentation[scene.labels == scene.target_id], minlength=8)
    assert int(np.argmax(truth)) == RED_CYLINDER  # the segment pointed at is the cylinder
    sent = fake.calls[0].body
    assert "the red cylinder" in json.dumps(sent)
