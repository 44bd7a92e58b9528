"""Whole episodes with the VLM policies: every service in its own process, the VLM gateway
talking to a fake OpenAI-compatible server through the real client, then replaying its cache."""

from __future__ import annotations

import dataclasses
import json
import re
import threading
from pathlib import Path
from typing import Any

import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.launch.manifest import DEFAULT_MANIFEST, Manifest
from services.launch.supervisor import Supervisor
from services.vlm_gateway.config import with_vlm_flags
from tests.conftest import free_port
from tests.vlm_gateway.fakes import FakeOpenAI

pytestmark = pytest.mark.slow
NS = "vlmtest"
MODEL = "fake-vl"
MAX_PICKS = 6  # the demo needs three picks; a few more leave room for a missed grasp
_GRASPABLE = re.compile(r"Object (\d+) is graspable\.")
_LABELLED = re.compile(r"The labelled objects in the image are: ([\d, ]+|none)\.")
_TARGET_SEEN = re.compile(r"visible in the image as object (\d+)\.")
_REJECTED = re.compile(r"^- answer \d+: object (\d+) ", re.MULTILINE)


class ChoosingOpenAIForTests(FakeOpenAI):
    """A FakeOpenAI that answers each VLM policy with a usable choice read from its prompt.

    The policy is told by the answer schema the request carries: VLM+GRASPS gets the first
    object its prompt calls graspable, VLM-SELECT the first labelled object that is not the
    target and that no earlier answer of the same choice had rejected (its prompt does not say
    which are graspable, so re-asks happen), VLM-FIXES-DG no dependencies. `answers` holds
    every answer sent, in order; `errors` the requests it could not read.
    """

    def __init__(self) -> None:
        super().__init__(answer_for=self.choose)
        self.answers: list[dict[str, Any]] = []
        self.errors: list[str] = []
        self._answers_lock = threading.Lock()

    def choose(self, body: dict[str, Any]) -> str:
        try:
            answer = self._answer(body)
        except (KeyError, IndexError, StopIteration, ValueError) as exc:
            with self._answers_lock:
                self.errors.append(f"{type(exc).__name__}: {exc}")
            return "{}"  # fails the gateway's schema check: the step shows it
        with self._answers_lock:
            self.answers.append(answer)
        return json.dumps(answer)

    @staticmethod
    def _answer(body: dict[str, Any]) -> dict[str, Any]:
        fields = set(body["response_format"]["json_schema"]["schema"]["properties"])
        content = body["messages"][-1]["content"]
        user = next(part["text"] for part in content if part["type"] == "text")
        reasoning = "test double"
        if "pick" in fields:
            return {"pick": int(_GRASPABLE.findall(user)[0]), "reasoning": reasoning}
        if "objects_to_remove" in fields:
            listed = _LABELLED.search(user)
            if listed is None:
                raise ValueError("no labelled objects in the VLM-SELECT prompt")
            ids = [int(i) for i in re.findall(r"\d+", listed.group(1))]
            seen = _TARGET_SEEN.search(user)
            skip = {int(i) for i in _REJECTED.findall(user)}
            skip |= {int(seen.group(1))} if seen else set()
            first = next(i for i in ids if i not in skip)
            return {"objects_to_remove": [first], "reasoning": reasoning}
        if "dependencies" in fields:
            return {"dependencies": [], "reasoning": reasoning}
        raise ValueError(f"no policy answers with the fields {sorted(fields)}")


@dataclasses.dataclass
class VlmCell:
    """The cell, its gateway in a supervisor of its own so that it can restart with new flags."""

    bus: Bus
    fake: ChoosingOpenAIForTests
    router: Router
    manifest: Manifest
    cache: Path
    logs: Path
    rest: Supervisor
    gateway: Supervisor | None = None
    mode: str = ""

    def use(self, backend: str) -> None:
        """(Re)start the gateway with `--vlm-backend backend` on the same cache, if not so."""
        if backend == self.mode:
            return
        if self.gateway is not None:
            self.gateway.stop()
        flags = ["--vlm-backend", backend, "--vlm-model", MODEL, "--vlm-cache", str(self.cache)]
        if backend == "openai":
            flags += ["--vlm-base-url", self.fake.base_url]
        manifest = only_gateway(with_vlm_flags(self.manifest, tuple(flags)))
        self.gateway = Supervisor(manifest, self.router.endpoint, NS, self.logs)
        self.gateway.start()
        self.gateway.wait_ready(60.0)
        self.rest.wait_ready(60.0)
        self.mode = backend
        keys = K.Keys(NS)
        for policy in ("vlm_grasps", "vlm_select", "vlm_fixes_dg"):
            key = keys.endpoint(K.policy_service(policy), K.HEALTH)
            health = self.bus.call(key, m.HealthRequest(), m.HealthReply, 10.0)
            assert health.detail.get("ready") == "yes", (policy, health.detail)


def only_gateway(manifest: Manifest) -> Manifest:
    """`manifest` with its VLM gateway alone (its flags included)."""
    return dataclasses.replace(manifest, services=(manifest.spec(K.VLM),))


def without_gateway(manifest: Manifest) -> Manifest:
    """`manifest` less its VLM gateway, in its start order."""
    services = tuple(s for s in manifest.services if s.name != K.VLM)
    return dataclasses.replace(manifest, services=services)


@pytest.fixture(scope="module")
def cell(tmp_path_factory, monkeypatch_module):
    """Router, fake provider, the default manifest's services; the gateway starts on `use`."""
    monkeypatch_module.setenv("OPENAI_API_KEY", "sk-fake")
    logs = tmp_path_factory.mktemp("logs")
    cache = tmp_path_factory.mktemp("vlm_cache")
    fake = ChoosingOpenAIForTests()
    router = Router(free_port())
    rest = Supervisor(without_gateway(DEFAULT_MANIFEST), router.endpoint, NS, logs)
    c: VlmCell | None = None
    try:
        rest.start()
        rest.wait_ready(120.0)
        bus = Bus.connect(router.endpoint, "vlmtest")
        c = VlmCell(bus, fake, router, DEFAULT_MANIFEST, cache, logs, rest)
        yield c
        bus.close()
    finally:
        if c is not None and c.gateway is not None:
            c.gateway.stop()
        rest.stop()
        router.close()
        fake.close()


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def run_episode(cell: VlmCell, policy: str, episode_id: str, seed: int = 0) -> m.EpisodeResult:
    return cell.bus.call(
        K.Keys(NS).endpoint(K.PLANNER, K.PLANNER_RUN),
        m.EpisodeRequest(
            scene="demo", policy=policy, seed=seed, max_picks=MAX_PICKS, episode_id=episode_id
        ),
        m.EpisodeResult,
        900.0,
    )


def describe(result: m.EpisodeResult) -> str:
    steps = "; ".join(
        f"{s.step}: {s.object_id} {s.outcome} vlm {s.vlm.calls}/{s.vlm.cached} cached"
        for s in result.steps
    )
    return f"{result.reason} ({result.detail}) after [{steps}]"


def answers_per_step(
    result: m.EpisodeResult, answers: list[dict[str, Any]]
) -> list[list[dict[str, Any]]]:
    """The fake's answers split by step, by the calls each step's VLM usage counts."""
    out, i = [], 0
    for s in result.steps:
        out.append(answers[i : i + s.vlm.calls])
        i += s.vlm.calls
    assert i == len(answers), f"steps count {i} VLM calls, the fake answered {len(answers)}"
    return out


@pytest.fixture(scope="module")
def recorded(cell):
    """One VLM+GRASPS episode against the fake provider: (result, fake answers, fake calls)."""
    cell.use("openai")
    start = len(cell.fake.answers)
    result = run_episode(cell, "vlm_grasps", "vlm-grasps-record")
    return result, cell.fake.answers[start:], len(cell.fake.calls)


def test_vlm_grasps_episode_counts_and_uses_the_fake_vlm_answers(recorded, cell):
    """VLM+GRASPS ends with a reason other than service_error; its steps count exactly the
    provider calls the fake saw, and each VLM-chosen step picks the object the fake answered."""
    result, answers, n_calls = recorded
    assert not cell.fake.errors, cell.fake.errors
    assert result.reason != "service_error", describe(result)
    assert result.success, describe(result)
    assert sum(s.vlm.calls for s in result.steps) == n_calls == len(answers) > 0
    assert all(s.vlm.cached == 0 for s in result.steps), describe(result)
    for step, said in zip(result.steps, answers_per_step(result, answers), strict=True):
        if said:
            assert step.vlm.backend == "openai" and step.vlm.model == MODEL
            assert step.vlm.input_tokens == 200 * len(said)  # the fake's usage, per call
            assert step.object_id == said[-1]["pick"], describe(result)
        else:
            assert step.object_id == 1 and step.outcome == "picked_target"  # the executive's


def test_replay_reproduces_the_vlm_grasps_episode_from_the_cache(recorded, cell):
    """The gateway restarted with --vlm-backend replay on the same cache gives the same episode:
    same objects in the same order, same outcome, every VLM call cached, no provider call."""
    first, _, _ = recorded
    cell.use("replay")
    before = len(cell.fake.calls)
    again = run_episode(cell, "vlm_grasps", "vlm-grasps-replay")
    assert len(cell.fake.calls) == before, "the replay gateway called the provider"
    assert again.initial_state_hash == first.initial_state_hash
    one = [(s.object_id, s.outcome, s.vlm.calls) for s in first.steps]
    two = [(s.object_id, s.outcome, s.vlm.calls) for s in again.steps]
    assert two == one, f"recorded: {describe(first)}\nreplayed: {describe(again)}"
    assert (again.success, again.reason, again.picks) == (first.success, first.reason, first.picks)
    for s in again.steps:
        assert s.vlm.cached == s.vlm.calls, describe(again)
        assert s.vlm.backend == ("replay" if s.vlm.calls else "")


@pytest.mark.parametrize("policy", ["vlm_select", "vlm_fixes_dg"])
def test_other_vlm_policies_run_an_episode_through_the_fake(cell, policy):
    """VLM-SELECT and VLM-FIXES-DG each run a demo episode on the fake's answers, ending with
    a reason other than service_error, their steps counting the provider calls made."""
    cell.use("openai")
    calls, start = len(cell.fake.calls), len(cell.fake.answers)
    result = run_episode(cell, policy, f"{policy}-record", seed=1)
    assert not cell.fake.errors, cell.fake.errors
    assert result.reason != "service_error", describe(result)
    made = len(cell.fake.calls) - calls
    assert sum(s.vlm.calls - s.vlm.cached for s in result.steps) == made > 0, describe(result)
    assert result.success, describe(result)
    said = answers_per_step(result, cell.fake.answers[start:])
    for step, answers in zip(result.steps, said, strict=True):
        if not answers:
            continue
        if policy == "vlm_select":
            assert step.object_id == answers[-1]["objects_to_remove"][0], describe(result)
        else:  # DG-SELECT's choice on a graph with none of the VLM's dependencies
            assert "graph from 0 VLM dependencies" in step.detail, step.detail
