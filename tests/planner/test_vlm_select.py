"""VLM-SELECT and the shared VLM policy machinery against a scripted gateway."""

from __future__ import annotations

import json

import pytest

from protocol.errors import (
    InvalidRequest,
    PlanningFailed,
    RequestTimeout,
    ServiceUnavailable,
    VlmBadAnswer,
)
from services.planner.policies.vlm_ask import VlmPolicyConfig
from services.planner.policies.vlm_select import VlmSelectPolicy
from tests.planner.vlm_doubles import DirectBusForTests, ScriptedGatewayForTests, select_request


def answer(*ids: int, reasoning: str = "because") -> str:
    return json.dumps({"objects_to_remove": list(ids), "reasoning": reasoning})


def policy(script, config=None, detail=None, gateway=True):
    gw = ScriptedGatewayForTests(script, detail)
    bus = DirectBusForTests("c0", *([gw] if gateway else []))
    return VlmSelectPolicy("0", "c0", config or VlmPolicyConfig(), client=bus), gw


def test_first_object_of_the_order_is_executed():
    """Only the first id of "objects_to_remove" is chosen; usage and schema are sent and kept."""
    p, gw = policy([answer(2, 1)])
    reply = p.select(select_request())
    assert reply.object_id == 2 and reply.policy == "vlm_select" and reply.fallback == ""
    assert "[2, 1]" in reply.rationale and "because" in reply.rationale
    assert (reply.vlm.calls, reply.vlm.input_tokens, reply.vlm.output_tokens) == (1, 100, 10)
    assert reply.vlm.backend == "scripted-for-tests"
    sent = gw.requests[0]
    assert json.loads(sent.response_schema)["required"] == ["objects_to_remove", "reasoning"]
    assert sent.images[0].media_type == "image/png" and sent.images[0].data.startswith(b"\x89PNG")
    assert "the red mug" in sent.user and "objects in the image are: 1, 2, 3." in sent.user
    assert sent.deadline_s <= VlmPolicyConfig().call_deadline_s and sent.episode_id == "e"


def test_unknown_and_ungraspable_ids_are_reasked_with_the_reason():
    """An unknown id, then a non-graspable one, are re-asked; each follow-up says why."""
    p, gw = policy([answer(7), answer(3), answer(1)])
    reply = p.select(select_request(candidates=(1, 2), visible=(1, 2, 3)))
    assert reply.object_id == 1 and reply.vlm.calls == 3
    assert "Your previous answers" not in gw.requests[0].user
    assert "object 7 is not one of the labelled objects (1, 2, 3)" in gw.requests[1].user
    second = gw.requests[2].user
    assert "object 7 is not one" in second and "object 3 cannot be grasped now" in second


def test_target_as_first_object_is_reasked():
    """Naming the target (which the executive could not pick) is re-asked."""
    p, gw = policy([answer(9), answer(2)])
    assert p.select(select_request(target_visible=True)).object_id == 2
    assert "object 9 is the target" in gw.requests[1].user


def test_reasks_are_bounded_then_the_step_fails():
    """After max_reasks re-asks the choice fails with PlanningFailed naming every problem."""
    p, gw = policy([answer(3)] * 5, VlmPolicyConfig(max_reasks=2))
    with pytest.raises(PlanningFailed, match="no usable choice after 3 answers") as exc:
        p.select(select_request())
    assert len(gw.requests) == 3 and exc.value.evidence["vlm_calls"] == 3


def test_off_schema_answers_are_retried_then_the_step_fails():
    """Unparsable or off-schema answers (ours or the gateway's check) are retried, bounded."""
    script = ["not json", json.dumps({"pick": 1}), VlmBadAnswer("breaks the schema")]
    p, gw = policy(script, VlmPolicyConfig(max_retries=2))
    with pytest.raises(PlanningFailed, match="3 unusable answers") as exc:
        p.select(select_request())
    assert len(gw.requests) == 3
    assert "not valid JSON for the schema" in gw.requests[1].user
    assert "unknown field `pick`" in str(exc.value)  # names what was wrong


def test_off_schema_answer_then_good_one():
    """A retried answer that parses is used (code fences are tolerated)."""
    p, _ = policy(["{oops", "```json\n" + answer(1) + "\n```"])
    reply = p.select(select_request())
    assert reply.object_id == 1 and reply.vlm.calls == 2


def test_a_rejected_answer_still_counts_its_tokens_and_cost():
    """The gateway's VlmBadAnswer carries what the provider billed; the step counts it."""
    billed = VlmBadAnswer("breaks the schema", input_tokens=900, output_tokens=30, cost_usd=0.002)
    p, _ = policy(["{oops", billed, answer(1)])
    usage = p.select(select_request()).vlm
    assert usage.calls == 3
    assert usage.input_tokens >= 900 and usage.output_tokens >= 30
    assert usage.cost_usd >= 0.002


def test_fallback_policy_chooses_and_is_recorded():
    """With --fallback random, an unusable VLM leaves the choice to RANDOM and says so."""
    p, _ = policy(["no"] * 3, VlmPolicyConfig(max_retries=1, fallback="random"))
    reply = p.select(select_request(candidates=(1, 2)))
    assert reply.fallback == "random" and reply.policy == "vlm_select"
    assert reply.object_id in (1, 2) and reply.vlm.calls == 2
    assert reply.rationale.startswith("VLM failed (2 unusable answers")
    assert "fallback random: uniform over 2 graspable objects" in reply.rationale


def test_gateway_errors_keep_their_kind_without_fallback():
    """A gateway timeout ends the step as an infrastructure error, not a planning failure."""
    p, gw = policy([RequestTimeout("provider too slow")])
    with pytest.raises(RequestTimeout, match="VLM gateway failed"):
        p.select(select_request())
    assert len(gw.requests) == 1
    p, _ = policy([], gateway=False)
    with pytest.raises(ServiceUnavailable):
        p.select(select_request())


def test_gateway_error_with_fallback_uses_it():
    """A gateway that does not answer leaves the choice to the fallback."""
    p, _ = policy([], VlmPolicyConfig(fallback="dg_select"), gateway=False)
    reply = p.select(select_request())
    assert reply.fallback == "dg_select" and reply.vlm.calls == 1


def test_missing_image_is_a_clear_error():
    """A request without the labelled image is refused, naming the executive's setting."""
    p, gw = policy([answer(1)])
    with pytest.raises(InvalidRequest, match="image_policies"):
        p.select(select_request(image=False))
    assert gw.requests == []


def test_ready_only_with_a_ready_gateway():
    """Ready when the gateway reports a backend; else not ready with the gateway's reason."""
    assert policy([])[0].unready_reason() == ""
    none = {"backend": "none", "model": "", "ready": "no", "why": "set GEMINI_API_KEY"}
    p, _ = policy([], detail=none)
    assert "backend 'none'" in p.unready_reason() and "GEMINI_API_KEY" in p.unready_reason()
    assert p.health_detail()["ready"] == "no"
    p, _ = policy([], gateway=False)
    assert "does not answer" in p.unready_reason()
    unbound = VlmSelectPolicy("0", "c0")
    assert "not connected" in unbound.unready_reason()


def test_readiness_probe_has_a_short_timeout():
    """The health probe uses the configured short timeout."""
    p, _ = policy([], VlmPolicyConfig(health_timeout_s=0.7))
    p.unready_reason()
    assert p.gateway is not None and p.gateway.client.timeouts == [0.7]


def test_unknown_fallback_is_a_config_error():
    """--fallback with an unknown name lists the valid ones."""
    from protocol.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown fallback") as exc:
        VlmPolicyConfig(fallback="greedy")
    assert exc.value.evidence["valid"] == ["random", "dg_select"]
