"""The console's web app and bridge without a browser or a router: a test-double bus."""

from __future__ import annotations

import asyncio
import base64
import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from aiohttp.test_utils import TestClient, TestServer

from protocol import keys as K
from protocol import messages as m
from protocol.errors import NotFound, RequestTimeout
from services.console import bridge as bridge_module
from services.console.bridge import Bridge
from services.console.service import SCENE_DIR, ConsoleConfig, ConsoleService, is_loopback
from services.console.web import make_app
from services.planner.labels_png import decode_labels, encode_labels
from services.planner.policies.human import HumanPolicy

NS = "webtest"


class BusForTests:
    """Test double of the bus: records calls, answers from a handler per key, keeps
    subscriptions so a test can publish into them."""

    def __init__(self, answers: dict[str, Callable[[Any], Any]]) -> None:
        self.answers = answers
        self.calls: list[tuple[str, Any]] = []
        self.subscribers: dict[str, Callable[[Any], None]] = {}

    def call(self, key: str, request: Any, _reply_type: type, _timeout_s: float) -> Any:
        self.calls.append((key, request))
        if key not in self.answers:
            raise NotFound(f"nothing serves {key}")
        return self.answers[key](request)

    def subscribe(self, key: str, _msg_type: type, callback: Callable[[Any], None]) -> None:
        self.subscribers[key] = callback


def _labels() -> np.ndarray:
    labels = np.zeros((40, 60), np.int32)
    labels[5:15, 5:20] = 3  # a candidate
    labels[20:30, 30:50] = 5  # blocked by 3
    return labels


def _select_request() -> m.SelectRequest:
    return m.SelectRequest(
        episode_id="e1",
        step=0,
        target_id=5,
        target_description="the red mug",
        target_visible=True,
        candidates=[
            m.Candidate(object_id=3, name="box", best_score=0.5, n_grasps=4, pixel_count=150)
        ],
        visible_ids=[3, 5, 7],
        blocked_by=[
            m.BlockedBy(blocked=5, blocker=3, weight=1.0),
            m.BlockedBy(blocked=7, blocker=5, weight=1.0),  # not about 5: not in its reason
        ],
        seed=0,
        labelled_png=b"\x89PNG-labelled",
        labels_png=encode_labels(_labels()),
    )


def _run(token: str, bridge: Bridge, body: Callable[[TestClient], Any]) -> Any:
    async def go() -> Any:
        async with TestClient(TestServer(make_app(bridge, token))) as client:
            return await body(client)

    return asyncio.run(go())


def _bridge(answers: dict[str, Callable[[Any], Any]] | None = None) -> tuple[Bridge, BusForTests]:
    bus = BusForTests(answers or {})
    bridge = Bridge(bus, NS, SCENE_DIR)  # type: ignore[arg-type]  # a test double
    bridge.start()
    return bridge, bus


def test_labels_png_round_trips_ids_above_255():
    """The 16-bit label PNG keeps every id exactly, including ids above 255."""
    labels = _labels()
    labels[0, 0] = 300
    assert np.array_equal(decode_labels(encode_labels(labels)), labels)


def test_loopback_detection():
    """Only loopback addresses go without a token."""
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5")
    assert ConsoleService(ConsoleConfig(ns=NS)).token == ""
    assert len(ConsoleService(ConsoleConfig(ns=NS, bind="0.0.0.0")).token) >= 20


def test_posts_need_the_token_when_there_is_one():
    """With a token: a POST or websocket without it, or with a wrong one, is 403; with it
    (header or query) it reaches the planner; the page itself stays readable."""
    policy_key = K.Keys(NS).endpoint(K.PLANNER, K.PLANNER_SET_POLICY)
    bridge, bus = _bridge(
        {policy_key: lambda r: m.SetPolicyReply(policy=r.policy, previous="random")}
    )

    async def body(client: TestClient) -> list[int]:
        statuses = []
        for headers, url in (
            ({}, "/api/policy"),
            ({"X-Torc-Token": "wrong"}, "/api/policy"),
            ({"X-Torc-Token": "s3cret"}, "/api/policy"),
            ({}, "/api/policy?token=s3cret"),
        ):
            r = await client.post(url, json={"policy": "oracle"}, headers=headers)
            statuses.append(r.status)
        statuses.append((await client.get("/")).status)
        statuses.append((await client.get("/api/state")).status)
        statuses.append((await client.get("/api/policy?token=s3cret")).status)  # POST only
        statuses.append((await client.get("/ws")).status)  # the websocket needs it too
        ws = await client.ws_connect("/ws?token=s3cret")
        await ws.close()
        return statuses

    assert _run("s3cret", bridge, body) == [403, 403, 200, 200, 200, 403, 405, 403]
    assert [k for k, _ in bus.calls if k == policy_key] == [policy_key, policy_key]


def test_post_must_be_same_origin_json():
    """A form POST or one from another origin is refused before reaching the bus."""
    bridge, bus = _bridge()

    async def body(client: TestClient) -> list[int]:
        form = await client.post("/api/policy", data={"policy": "oracle"})
        foreign = await client.post(
            "/api/policy", json={"policy": "oracle"}, headers={"Origin": "http://evil.example"}
        )
        return [form.status, foreign.status]

    assert _run("", bridge, body) == [415, 403]
    assert not any(k.endswith(K.PLANNER_SET_POLICY) for k, _ in bus.calls)


def test_refused_policy_switch_shows_the_planners_text():
    """The planner's refusal reaches the page as its own text."""
    key = K.Keys(NS).endpoint(K.PLANNER, K.PLANNER_SET_POLICY)

    def refuse(_request: Any) -> Any:
        raise NotFound("policy 'nope' has no live service in cell 'webtest'")

    bridge, _ = _bridge({key: refuse})

    async def body(client: TestClient) -> tuple[int, dict]:
        r = await client.post("/api/policy", json={"policy": "nope"})
        return r.status, await r.json()

    status, out = _run("", bridge, body)
    assert status == 409 and out == {
        "ok": False,
        "error": "policy 'nope' has no live service in cell 'webtest'",
    }


def test_click_is_looked_up_in_the_labels_and_answered_by_the_policy():
    """A click on object 3's pixels answers 3 (accepted); on object 5 the HUMAN policy's
    reason comes back; the prompt's labels reach the page for hovering."""
    keys = K.Keys(NS)
    human = HumanPolicy(timeout_s=5.0, ns=NS)
    prompt = human.prompt_for(_select_request())
    human._prompt = prompt  # the open question, as `choose` would leave it
    bridge, bus = _bridge({keys.human_answer(): human.answer})
    bus.subscribers[keys.human_prompt()](prompt)

    async def body(client: TestClient) -> list[dict]:
        labels = await (await client.get(f"/api/prompt/{prompt.prompt_id}/labels")).json()
        ids = np.frombuffer(base64.b64decode(labels["data"]), np.uint8)
        assert ids.reshape(labels["height"], labels["width"])[10, 10] == 3
        out = []
        for x, y in ((40, 25), (0, 0), (10, 10)):  # object 5, background, object 3
            r = await client.post(
                "/api/click", json={"prompt_id": prompt.prompt_id, "x": x, "y": y}
            )
            out.append(await r.json())
        return out

    blocked, background, chosen = _run("", bridge, body)
    assert blocked == {
        "accepted": False,
        "reason": "the target has no valid grasp: blocked by object 3",
        "object_id": 5,
    }
    assert background["accepted"] is False and background["object_id"] == 0
    assert chosen == {"accepted": True, "reason": "", "object_id": 3}
    assert human._choice == 3
    assert bridge.state()["prompt"] is None


def test_human_policy_refuses_stale_prompts_and_times_out():
    """An unknown prompt id is NotFound; no answer within the timeout is a RequestTimeout."""
    human = HumanPolicy(timeout_s=0.2, ns=NS)
    with pytest.raises(NotFound):
        human.answer(m.HumanAnswer(prompt_id="nope", object_id=3))
    with pytest.raises(RequestTimeout, match="nobody chose an object"):
        human.select(_select_request())
    assert human.pending(m.HumanPendingRequest()).prompt is None


def test_step_event_is_kept_and_served_as_a_picture():
    """A step event's picture is served under /img/<episode>/<step>.png and listed in state."""
    bridge, bus = _bridge()
    seen: list[dict] = []
    bridge.add_listener(seen.append)
    record = m.StepRecord(
        step=0, policy="random", object_id=3, object_name="box", grasp_score=0.5,
        outcome="picked", detail="", picks=1, drops=0, target_visible=False,
        service_s={"grasp": 0.5}, step_s=2.0, disturbed_ids=[],
    )  # fmt: skip
    event = m.StepEvent(episode_id="e1", record=record, snapshot_png=b"\x89PNG-step")
    bus.subscribers[K.Keys(NS).events()](event)

    async def body(client: TestClient) -> tuple[bytes, dict]:
        img = await (await client.get("/img/e1/0.png")).read()
        return img, await (await client.get("/api/state")).json()

    img, state = _run("", bridge, body)
    assert img == b"\x89PNG-step"
    assert [s["record"]["object_id"] for s in state["steps"]] == [3]
    assert seen[-1]["type"] == "step" and seen[-1]["image"] == "/img/e1/0.png"
    assert "demo" in state["scenes"]


def test_step_pictures_are_kept_up_to_a_byte_budget_oldest_first(monkeypatch):
    """Past the budget the oldest pictures go, the newest stays, and the byte count holds."""
    monkeypatch.setattr(bridge_module, "MAX_IMAGE_BYTES", 250)
    bridge, bus = _bridge()
    record = m.StepRecord(
        step=0, policy="random", object_id=3, object_name="box", grasp_score=0.5,
        outcome="picked", detail="", picks=1, drops=0, target_visible=False,
        service_s={"grasp": 0.5}, step_s=2.0, disturbed_ids=[],
    )  # fmt: skip
    for step in range(5):
        event = m.StepEvent(
            episode_id="e1",
            record=dataclasses.replace(record, step=step),
            snapshot_png=bytes([step]) * 100,
        )
        bus.subscribers[K.Keys(NS).events()](event)
    assert [bridge.image("e1", s) is not None for s in range(5)] == [False] * 3 + [True] * 2
    assert bridge.image("e1", 4) == bytes([4]) * 100
