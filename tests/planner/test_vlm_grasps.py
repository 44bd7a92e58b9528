"""VLM+GRASPS: grasp dependencies as sentences, the pick executed or re-asked."""

from __future__ import annotations

import json

import pytest

from protocol import messages as m
from protocol.errors import PlanningFailed
from services.planner.policies.vlm_ask import VlmPolicyConfig
from services.planner.policies.vlm_grasps import VlmGraspsPolicy, grasp_sentences
from tests.planner.vlm_doubles import DirectBusForTests, ScriptedGatewayForTests, select_request

BLOCKED = [
    m.BlockedBy(blocked=3, blocker=2, weight=0.7),
    m.BlockedBy(blocked=3, blocker=1, weight=0.3),
    m.BlockedBy(blocked=9, blocker=3, weight=1.0),
]


def pick(oid: int) -> str:
    return json.dumps({"pick": oid, "reasoning": "r"})


def policy(script, config=None):
    gw = ScriptedGatewayForTests(script)
    bus = DirectBusForTests("c0", gw)
    return VlmGraspsPolicy("0", "c0", config or VlmPolicyConfig(), client=bus), gw


def test_sentences_state_graspable_and_blocked_objects():
    """One sentence per graspable object and per blocked-by edge, the target's included."""
    req = select_request(candidates=(1, 2), visible=(1, 2, 3, 4), blocked=BLOCKED,
                         target_visible=True)  # fmt: skip
    assert grasp_sentences(req) == [
        "Object 1 is graspable.",
        "Object 2 is graspable.",
        "Object 3 is blocked by object 1.",
        "Object 3 is blocked by object 2.",
        "Object 4 has no valid grasp.",
        "Object 9 is blocked by object 3.",
    ]


def test_pick_is_parsed_and_executed():
    """A graspable pick is chosen; the prompt carries the sentences and the target."""
    p, gw = policy([pick(2)])
    reply = p.select(select_request(candidates=(1, 2), visible=(1, 2, 3), blocked=BLOCKED))
    assert reply.object_id == 2 and reply.vlm.calls == 1 and "VLM pick 2: r" in reply.rationale
    user = gw.requests[0].user
    assert "Object 3 is blocked by object 2." in user and "Object 1 is graspable." in user
    assert "the red mug" in user
    assert json.loads(gw.requests[0].response_schema)["required"] == ["pick", "reasoning"]


def test_unpickable_choice_is_reasked_with_the_graspable_ones():
    """A blocked choice is re-asked, the follow-up naming why and the graspable objects."""
    p, gw = policy([pick(3), pick(1)])
    reply = p.select(select_request(candidates=(1, 2), visible=(1, 2, 3), blocked=BLOCKED))
    assert reply.object_id == 1 and reply.vlm.calls == 2
    assert "object 3 is not graspable now; the graspable objects are 1, 2" in gw.requests[1].user


def test_off_schema_answers_fail_the_step():
    """An answer without "pick" is retried max_retries times, then the step fails."""
    p, gw = policy([json.dumps({"reasoning": "x"})] * 2, VlmPolicyConfig(max_retries=1))
    with pytest.raises(PlanningFailed, match="2 unusable answers"):
        p.select(select_request())
    assert len(gw.requests) == 2
