"""Choosing a selection policy: unknown or stopped ones are refused and the active one stays.

The planner's own refusal is tested here with its handlers called directly (a test double
stands in for the bus), next to the commands that rely on it.
"""

from __future__ import annotations

import pytest

from protocol import messages as m
from protocol.errors import ConfigError, NotFound
from services.launch.demo import check_policy
from services.launch.manifest import DEFAULT_MANIFEST
from services.launch.policy import format_policies
from services.planner.config import ExecutiveConfig
from services.planner.service import PlannerService

NS = "t"


class FakeBus:
    """Answers liveliness queries from a fixed token list; records every call."""

    def __init__(self, services: list[str]) -> None:
        self.tokens = [f"torc/{NS}/alive/{s}/{s.replace('/', '-')}-0" for s in services]
        self.calls: list[str] = []

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        assert key_expr == f"torc/{NS}/alive/**"
        return sorted(self.tokens)

    def call(self, key, request, reply_type, timeout_s):
        self.calls.append(key)
        raise NotFound(f"the fake bus serves nothing ({key})")

    def publish(self, key, msg) -> None:
        self.calls.append(f"publish {key}")


def planner(services: list[str]) -> tuple[PlannerService, FakeBus]:
    service = PlannerService(ExecutiveConfig(ns=NS, default_policy="random", snapshots=False))
    bus = FakeBus(services)
    service.on_connect(bus)
    return service, bus


def test_planner_lists_live_policies_from_liveliness_tokens():
    """Only `policy/*` tokens count, each name once however many instances hold one."""
    service, bus = planner(["sim", "policy/random", "policy/oracle", "planner"])
    bus.tokens.append(f"torc/{NS}/alive/policy/oracle/policy-oracle-1")
    assert service.live_policies() == ["oracle", "random"]


def test_set_policy_switches_to_a_live_policy():
    """A live policy becomes active; the reply names it and the previous one."""
    service, _ = planner(["policy/random", "policy/oracle"])
    reply = service.set_policy(m.SetPolicyRequest(policy="oracle"))
    assert (reply.policy, reply.previous) == ("oracle", "random")
    assert service.health_detail() == {"policy": "oracle"}


def test_set_policy_refuses_a_policy_with_no_live_service():
    """An unknown (or stopped) policy raises NotFound naming the live ones; active stays."""
    service, _ = planner(["policy/random", "policy/dg_select"])
    with pytest.raises(NotFound, match="running: dg_select, random") as info:
        service.set_policy(m.SetPolicyRequest(policy="nonexistent"))
    assert "stays 'random'" in str(info.value)
    assert service.health_detail() == {"policy": "random"}


def test_set_policy_refuses_a_name_that_is_no_key_segment():
    """A policy name with a '/' is a config error before any liveliness query."""
    service, _ = planner(["policy/random"])
    with pytest.raises(ConfigError, match="policy name"):
        service.set_policy(m.SetPolicyRequest(policy="a/b"))


def test_run_episode_refuses_a_policy_with_no_live_service_before_resetting():
    """run_episode with a stopped policy fails at once: the simulator is never asked."""
    service, bus = planner(["sim", "policy/random"])
    request = m.EpisodeRequest(scene="demo", policy="oracle", seed=0, max_picks=3, episode_id="e")
    with pytest.raises(NotFound, match="'oracle' has no live service"):
        service.run_episode(request)
    assert bus.calls == []
    assert service.health_detail() == {"policy": "random"}


def test_demo_refuses_a_policy_that_its_manifest_does_not_start():
    """`torc demo --policy X` names the manifest's policies when X is not one of them."""
    check_policy(DEFAULT_MANIFEST, "dg_select")
    with pytest.raises(ConfigError, match="available: random, dg_select, oracle"):
        check_policy(DEFAULT_MANIFEST, "nonexistent")


def test_cmd_demo_refuses_an_unknown_policy_before_starting_anything(tmp_path, capsys):
    """`torc demo --policy nonexistent` exits 2 at once and creates no output folder."""
    from services.launch.cli import main

    out = tmp_path / "demo"
    assert main(["demo", "--policy", "nonexistent", "--out", str(out)]) == 2
    assert "policy 'nonexistent' is not in manifest" in capsys.readouterr().err
    assert not out.exists()


def test_policy_table_marks_the_active_policy():
    """The listing stars the active policy and says when it has no live service."""
    text = format_policies({"oracle": 1, "random": 2}, "random")
    assert text.splitlines()[1:] == [
        "  oracle            1",
        "* random            2",
        "active: random",
    ]
    assert format_policies({"oracle": 1}, "random").endswith(
        "active: random (no live service: its steps will fail)"
    )
    assert format_policies({}, None).splitlines()[1:] == [
        "  (no live policy service)",
        "active: unknown (no planner answers in this cell)",
    ]
