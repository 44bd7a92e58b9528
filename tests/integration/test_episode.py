"""Whole episodes with every service in its own process over an in-process router."""

from __future__ import annotations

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
NS = "itest"


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """Router + every service of the default manifest; yields (bus, supervisor)."""
    router = Router(free_port())
    sup = Supervisor(DEFAULT_MANIFEST, router.endpoint, NS, tmp_path_factory.mktemp("logs"))
    sup.start()
    try:
        sup.wait_ready(120.0)
        bus = Bus.connect(router.endpoint, "itest")
        yield bus, sup
        bus.close()
    finally:
        sup.stop()
        router.close()


def _run(bus: Bus, seed: int, events: list | None = None) -> m.EpisodeResult:
    keys = K.Keys(NS)
    if events is not None:
        bus.subscribe(keys.events(), m.StepEvent, events.append)
    return bus.call(
        keys.endpoint(K.PLANNER, K.PLANNER_RUN),
        m.EpisodeRequest(
            scene="demo", policy="random", seed=seed, max_picks=10, episode_id=f"itest-{seed}"
        ),
        m.EpisodeResult,
        900.0,
    )


def test_episode_puts_the_hidden_target_in_the_bin(cell):
    """RANDOM removes blockers until the hidden target is picked; the sim says it is in the bin."""
    bus, _ = cell
    events: list[m.StepEvent] = []
    result = _run(bus, seed=0, events=events)
    assert result.success, result.detail
    assert result.picks >= 3  # the demo needs at least two removals before the target
    assert not result.steps[0].target_visible
    assert result.steps[-1].object_id == 1 and result.steps[-1].outcome == "picked_target"
    state = bus.call(K.Keys(NS).endpoint(K.SIM, K.SIM_STATE), m.SimStateRequest(), m.SimState, 10)
    assert 1 in state.in_bin_ids
    time.sleep(0.3)  # the last event may still be in flight
    assert [e.record.step for e in events] == list(range(len(result.steps)))
    assert all(e.snapshot_png.startswith(b"\x89PNG") for e in events)


def test_killed_service_fails_fast_and_is_restarted(cell):
    """A SIGKILLed sim makes calls fail within their timeout, the episode ends with a reason,
    and the supervisor brings the sim back."""
    bus, sup = cell
    keys = K.Keys(NS)
    sup.kill("sim")
    t0 = time.perf_counter()
    with pytest.raises((ServiceUnavailable, RequestTimeout)):
        bus.call(keys.endpoint(K.SIM, K.HEALTH), m.HealthRequest(), m.HealthReply, 3.0)
    assert time.perf_counter() - t0 < 4.0
    result = bus.call(
        keys.endpoint(K.PLANNER, K.PLANNER_RUN),
        m.EpisodeRequest(scene="demo", policy="random", seed=1, max_picks=1, episode_id="k"),
        m.EpisodeResult,
        120.0,
    )
    if not result.success:
        assert result.reason in (
            "service_error",
            "step_failed",
            "pick_budget_spent",
            "no_graspable_object",
        )
    sup.wait_ready(60.0)
    reply = bus.call(keys.endpoint(K.SIM, K.HEALTH), m.HealthRequest(), m.HealthReply, 10.0)
    assert reply.service == "sim"
    assert sup.restarts()["sim-0"] >= 1
