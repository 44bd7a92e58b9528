"""The segmenter service, its own process on the bus, with Grounded SAM 2 loaded from weight
files as a user's would be (random values): what it answers, and clear errors for bad
requests, missing weights and a checkpoint of another model."""

from __future__ import annotations

import numpy as np
import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ConfigError, InvalidRequest, ServiceUnavailable
from protocol.router import Router
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import Supervisor
from services.segmenter.compose import ComposeConfig
from services.segmenter.grounded_sam2 import GroundedSam2, ModelPaths, prompt_text
from services.segmenter.service import SegmenterService
from tests.conftest import free_port

GOOD, WRONG = "seggood", "segwrong"


def _image() -> np.ndarray:
    rng = np.random.default_rng(0)
    rgb = np.full((120, 160, 3), 200, np.uint8)
    rgb[30:80, 20:70] = (200, 30, 30)  # a red block
    rgb[50:100, 90:140] = (30, 30, 200)  # a blue block
    return np.clip(rgb + rng.integers(-10, 10, rgb.shape), 0, 255).astype(np.uint8)


def _flags(paths: ModelPaths, config: str) -> tuple[str, ...]:
    return ("--gdino", str(paths.gdino_dir), "--sam2-checkpoint", str(paths.sam2_checkpoint),
            "--sam2-config", config, "--device", "cpu")  # fmt: skip


@pytest.fixture(scope="module")
def segmenters(random_weights, tmp_path_factory):
    """A segmenter with the random weights (ns GOOD), and one given SAM 2's small config for
    the tiny checkpoint (ns WRONG); yields the bus."""
    router = Router(free_port())
    logs = tmp_path_factory.mktemp("logs")
    sups = []
    try:
        for ns, config in ((GOOD, random_weights.sam2_config),
                           (WRONG, "configs/sam2.1/sam2.1_hiera_s.yaml")):  # fmt: skip
            spec = ServiceSpec(
                K.SEGMENTER, "services.segmenter", args=_flags(random_weights, config)
            )
            sup = Supervisor(Manifest(services=(spec,), name=ns), router.endpoint, ns, logs)
            sups.append(sup)
            sup.start()
        for sup in sups:
            sup.wait_ready(120.0)
        bus = Bus.connect(router.endpoint, "segtest")
        yield bus
        bus.close()
    finally:
        for sup in sups:
            sup.stop()
        router.close()


def _segment(bus: Bus, ns: str, request: m.SegmentRequest) -> m.SegmentReply:
    return bus.call(K.Keys(ns).endpoint(K.SEGMENTER, K.SEGMENT), request, m.SegmentReply, 60.0)


@pytest.mark.slow
def test_the_models_load_from_their_files_and_label_every_pixel_once(segmenters):
    health = segmenters.call(K.Keys(GOOD).endpoint(K.SEGMENTER, K.HEALTH), m.HealthRequest(),
                             m.HealthReply, 10.0)  # fmt: skip
    assert "Grounding DINO" in health.detail["model"] and "on cpu" in health.detail["model"]
    reply = _segment(
        segmenters, GOOD, m.SegmentRequest(rgb=_image(), target_description="the red box")
    )
    assert reply.labels.shape == (120, 160) and reply.labels.dtype == np.int32
    n = len(reply.scores)
    assert set(np.unique(reply.labels)) <= set(range(n + 1))
    for label in range(1, n + 1):  # every label kept has its pixels
        assert (reply.labels == label).sum() >= ComposeConfig().min_pixels
    assert all(0 <= s <= 1 for s in reply.scores)
    assert 0 <= reply.target_label <= n
    assert (reply.target_score > 0) == (reply.target_label > 0)
    assert reply.model == health.detail["model"]


@pytest.mark.slow
def test_bad_requests_and_a_wrong_checkpoint_get_clear_errors(segmenters):
    with pytest.raises(InvalidRequest, match="characters"):
        _segment(segmenters, GOOD, m.SegmentRequest(rgb=_image(), target_description="x" * 300))
    with pytest.raises(InvalidRequest, match="0x0"):
        _segment(segmenters, GOOD, m.SegmentRequest(rgb=np.zeros((0, 0, 3), np.uint8)))
    with pytest.raises(ServiceUnavailable, match="cannot load the segmentation models"):
        _segment(segmenters, WRONG, m.SegmentRequest(rgb=_image()))


def test_missing_weights_leave_the_service_up_but_unready(tmp_path):
    paths = ModelPaths(tmp_path / "gdino", tmp_path / "sam2.pt")
    with pytest.raises(ConfigError, match="no Grounding DINO model at"):
        GroundedSam2(paths)
    service = SegmenterService(lambda: GroundedSam2(paths))
    assert "not ready" in service.health_detail()["model"]
    with pytest.raises(ServiceUnavailable, match="no SAM 2 checkpoint"):
        service.segment(m.SegmentRequest(rgb=_image()))


def test_prompts_are_written_as_grounding_dino_reads_them():
    assert prompt_text("The  small red Mug") == "the small red mug."
    assert prompt_text("object.") == "object."
