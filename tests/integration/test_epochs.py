"""A sim killed and restarted in the middle of an episode never yields a success."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import RequestTimeout, ServiceUnavailable
from protocol.router import Router
from services.launch.manifest import DEFAULT_MANIFEST
from services.launch.supervisor import Supervisor
from tests.conftest import free_port

pytestmark = pytest.mark.slow
NS = "epochs"
POLICY = "itest_kill"  # a selection policy served by this test, which kills the sim
RESTART_TIMEOUT_S = 90.0  # the supervisor's backoff plus a sim start-up on loaded cores [s]


def _sim_epoch(bus: Bus, keys: K.Keys) -> str:
    reply = bus.call(keys.endpoint(K.SIM, K.HEALTH), m.HealthRequest(), m.HealthReply, 10.0)
    return reply.detail["epoch"]


def _wait_for_new_sim(bus: Bus, keys: K.Keys, old_epoch: str) -> str:
    """Block until a sim of an epoch other than `old_epoch` answers; its epoch."""
    deadline = time.monotonic() + RESTART_TIMEOUT_S
    while time.monotonic() < deadline:
        try:
            reply = bus.call(keys.endpoint(K.SIM, K.HEALTH), m.HealthRequest(), m.HealthReply, 2)
        except (ServiceUnavailable, RequestTimeout):
            time.sleep(0.2)  # the new process is still starting; no event says when it is up
            continue
        if reply.detail["epoch"] != old_epoch:
            return reply.detail["epoch"]
        time.sleep(0.2)
    raise AssertionError(f"no new sim within {RESTART_TIMEOUT_S} s")


def test_sim_killed_mid_episode_ends_with_service_error_naming_the_restart(tmp_path):
    """SIGKILL the sim while the policy chooses at step 0 and let the supervisor restart
    it (fresh scene) before the pick executes: the episode is a service_error whose detail
    names the restart and both epochs, not a success with objects picked twice."""
    keys = K.Keys(NS)
    router = Router(free_port())
    sup = Supervisor(DEFAULT_MANIFEST, router.endpoint, NS, tmp_path)
    sup.start()
    bus = Bus.connect(router.endpoint, "itest", workers=2)
    try:
        sup.wait_ready(180.0)
        old_epoch = _sim_epoch(bus, keys)
        seen: dict[str, str] = {}
        killed = threading.Event()

        def select(request: m.SelectRequest) -> m.SelectReply:
            if not killed.is_set():
                pid = sup.pids()["sim-0"]
                os.kill(pid, signal.SIGKILL)
                killed.set()
                seen["new_epoch"] = _wait_for_new_sim(bus, keys, old_epoch)
            choice = request.candidates[0].object_id
            return m.SelectReply(object_id=choice, policy=POLICY, rationale="first candidate")

        bus.serve(keys.policy_select(POLICY), m.SelectRequest, select)
        bus.declare_alive(keys.alive(K.policy_service(POLICY), "0"))
        bus.wait_alive(keys.alive(K.policy_service(POLICY), "0"), 10.0)
        result = bus.call(
            keys.endpoint(K.PLANNER, K.PLANNER_RUN),
            m.EpisodeRequest(
                scene="demo", policy=POLICY, seed=0, max_picks=10, episode_id="epochs-0"
            ),
            m.EpisodeResult,
            600.0,
        )
        assert killed.is_set(), "the demo's first step asked no policy"
        assert not result.success
        assert result.reason == "service_error", result.detail
        assert "sim restarted during the episode" in result.detail
        assert f"epoch {old_epoch} -> {seen['new_epoch']}" in result.detail
        assert sup.restarts()["sim-0"] >= 1
    finally:
        bus.close()
        sup.stop()
        router.close()
