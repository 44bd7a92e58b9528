"""A VLM policy service in its own process, over an in-process router, with a scripted gateway."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from services.common.runtime import bind
from tests.planner.vlm_doubles import ScriptedGatewayForTests, select_request

NS = "vlmproc"


@pytest.mark.slow
def test_vlm_grasps_process_asks_the_gateway_and_reports_readiness(router):
    """The process answers a select from the gateway's scripted answer (after a re-ask), and
    its health turns "not ready" with the reason once the gateway reports no backend."""
    gateway = ScriptedGatewayForTests(
        [json.dumps({"pick": 3, "reasoning": "r"}), json.dumps({"pick": 2, "reasoning": "r"})]
    )
    gateway_bus = Bus.connect(router.endpoint, K.VLM, workers=2)
    bind(gateway, gateway_bus, NS)
    client = Bus.connect(router.endpoint, "test")
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.planner.policies.vlm_grasps", "--connect",
         router.endpoint, "--ns", NS, "--instance", "p0", "--fallback", "random"],
    )  # fmt: skip
    try:
        client.wait_alive(K.Keys(NS).alive(K.policy_service("vlm_grasps"), "p0"), timeout_s=30.0)
        health_key = K.Keys(NS).endpoint(K.policy_service("vlm_grasps"), K.HEALTH)
        health = client.call(health_key, m.HealthRequest(), m.HealthReply, 10.0)
        assert health.detail["ready"] == "yes" and health.detail["fallback"] == "random"
        reply = client.call(
            K.Keys(NS).policy_select("vlm_grasps"),
            select_request(candidates=(1, 2), visible=(1, 2, 3)),
            m.SelectReply,
            20.0,
        )
        assert reply.object_id == 2 and reply.vlm.calls == 2 and reply.fallback == ""
        assert "object 3 is not graspable now" in gateway.requests[1].user
        gateway.detail = {"backend": "none", "model": "", "ready": "no", "why": "no API key"}
        health = client.call(health_key, m.HealthRequest(), m.HealthReply, 10.0)
        assert health.detail["ready"] == "no" and "no API key" in health.detail["why"]
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        client.close()
        gateway_bus.close()
