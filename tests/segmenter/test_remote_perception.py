"""Perception's `remote` backend over the bus, each service its own process: with the GPU
server's segmenter gone the episode ends with a reason naming it; with the segmenter up
(random weights) a frame goes sim -> perception -> segmenter -> perception -> caller."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ServiceUnavailable
from protocol.router import Router
from services.launch.manifest import Manifest, ServiceSpec, lean_cell
from services.launch.supervisor import Supervisor
from services.perception.backends import with_perception_flags
from tests.conftest import free_port
from tests.segmenter.conftest import needs_gpu_stack

pytestmark = pytest.mark.slow
NS = "remote"
KEYS = K.Keys(NS)


def without_segmenter(manifest: Manifest) -> Manifest:
    return dataclasses.replace(
        manifest, services=tuple(s for s in manifest.services if s.name != K.SEGMENTER)
    )


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """A lean cell whose perception asks a segmenter that is not started (yet)."""
    manifest = with_perception_flags(lean_cell("remote"), ("--segmentation", "remote"))
    assert [s.name for s in manifest.services].index(K.SEGMENTER) < [
        s.name for s in manifest.services
    ].index(K.PERCEPTION)  # `remote` adds the segmenter beside perception
    router = Router(free_port())
    logs = tmp_path_factory.mktemp("logs")
    sup = Supervisor(without_segmenter(manifest), router.endpoint, NS, logs)
    try:
        sup.start()
        sup.wait_ready(120.0)
        bus = Bus.connect(router.endpoint, "remotetest")
        yield bus, router, logs
        bus.close()
    finally:
        sup.stop()
        router.close()


def test_a_dead_segmenter_ends_the_episode_with_a_reason(cell):
    bus, _, _ = cell
    result = bus.call(
        KEYS.endpoint(K.PLANNER, K.PLANNER_RUN),
        m.EpisodeRequest(scene="demo", policy="random", seed=0, max_picks=2, episode_id="dead"),
        m.EpisodeResult,
        300.0,
    )
    assert not result.success and result.picks == 0
    assert result.reason == "service_error", result
    assert "segmenter" in result.detail and "perception" in result.detail, result.detail
    with pytest.raises(ServiceUnavailable, match="segmenter"):
        bus.call(KEYS.endpoint(K.PERCEPTION, K.PERCEIVE), _request(bus), m.SceneState, 30.0)


def _request(bus: Bus) -> m.PerceiveRequest:
    obs = bus.call(KEYS.endpoint(K.SIM, K.SIM_OBSERVE), m.ObserveRequest(), m.Observation, 30.0)
    blind = dataclasses.replace(obs, segmentation=np.zeros_like(obs.segmentation))
    return m.PerceiveRequest(observation=blind, target_id=0, episode_id="remote",
                             target_description="the small red mug")  # fmt: skip


def test_a_frame_goes_through_the_gpu_servers_segmenter(cell, random_weights):
    needs_gpu_stack()
    bus, router, logs = cell
    flags = ("--gdino", str(random_weights.gdino_dir),
             "--sam2-checkpoint", str(random_weights.sam2_checkpoint),
             "--sam2-config", random_weights.sam2_config, "--device", "cpu")  # fmt: skip
    spec = ServiceSpec(K.SEGMENTER, "services.segmenter", args=flags)
    gpu = Supervisor(Manifest(services=(spec,), name="gpu"), router.endpoint, NS, logs)
    try:
        gpu.start()
        gpu.wait_ready(120.0)
        health = bus.call(KEYS.endpoint(K.SEGMENTER, K.HEALTH), m.HealthRequest(),
                          m.HealthReply, 10.0)  # fmt: skip
        assert "Grounding DINO" in health.detail["model"], health.detail
        request = _request(bus)
        scene = bus.call(KEYS.endpoint(K.PERCEPTION, K.PERCEIVE), request, m.SceneState, 60.0)
    finally:
        gpu.stop()
    assert not scene.world_ids
    assert scene.labels.shape == request.observation.rgb.shape[:2]
    assert scene.labels.dtype == np.int32
    ids = {o.object_id for o in scene.objects}
    assert ids <= set(np.unique(scene.labels)) - {0}
    assert scene.target_id == 0 or scene.target_id in set(np.unique(scene.labels))
    assert 0.0 <= scene.target_confidence <= 1.0
