"""The gateway as its own process over an in-process Zenoh router, called over the bus."""

from __future__ import annotations

import json

import pytest

from protocol import codec
from protocol import keys as K
from protocol.bus import Bus
from protocol.errors import DecodeError, VlmCacheMiss
from protocol.messages import ErrorReply, HealthReply, HealthRequest
from protocol.messages.vlm import VlmReply
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import Supervisor
from tests.vlm_gateway.helpers import request

NS = "vlmtest"
READY_S = 60.0


def _cell(router, tmp_path, *args: str, env: dict[str, str] | None = None) -> Supervisor:
    spec = ServiceSpec(K.VLM, "services.vlm_gateway", args=("--vlm-cache", str(tmp_path), *args))
    return Supervisor(Manifest((spec,), name="vlm"), router.endpoint, NS, tmp_path / "logs", env)


@pytest.mark.slow
def test_generate_over_the_bus_survives_a_malformed_message(router, tmp_path, fake_gemini):
    """Over the bus the gateway answers generate from the fake Gemini, answers garbage bytes
    with a typed decode error and keeps serving; a replay gateway restarted on the same
    cache then answers the same request from the cache and refuses an unrecorded one."""
    keys = K.Keys(NS)
    key = keys.endpoint(K.VLM, K.VLM_GENERATE)
    gemini = ("--vlm-backend", "gemini", "--vlm-base-url", fake_gemini.base_url)
    with _cell(router, tmp_path, *gemini, env={"GEMINI_API_KEY": "test-key"}) as sup:
        sup.wait_ready(READY_S)
        with Bus.connect(router.endpoint, "test") as bus:
            health = bus.call(keys.endpoint(K.VLM, K.HEALTH), HealthRequest(), HealthReply, 5.0)
            assert (health.detail["backend"], health.detail["ready"]) == ("gemini", "yes")
            reply = bus.call(key, request(), VlmReply, 15.0)
            assert (json.loads(reply.json), reply.cached) == ({"object_id": 3}, False)
            raw = list(bus.session.get(key, payload=b"\xc1 not msgpack", timeout=5.0))
            assert raw[0].err is not None
            error = codec.decode(raw[0].err.payload.to_bytes(), ErrorReply)
            assert (error.code, error.service) == ("decode", K.VLM)
            with pytest.raises(DecodeError):
                bus.call(key, HealthRequest(), VlmReply, 5.0)  # a message of the wrong type
            assert bus.call(key, request(), VlmReply, 15.0).cached
    with _cell(router, tmp_path, "--vlm-backend", "replay") as sup:
        sup.wait_ready(READY_S)
        with Bus.connect(router.endpoint, "test") as bus:
            assert bus.call(key, request(), VlmReply, 15.0).cached
            with pytest.raises(VlmCacheMiss):
                bus.call(key, request(user="never asked"), VlmReply, 15.0)
    assert len(fake_gemini.calls) == 1
