"""The gateway's generate handler, called directly, with the real SDKs against fake servers."""

from __future__ import annotations

import json
import threading
import time

import pytest

from protocol.errors import (
    InvalidRequest,
    RequestTimeout,
    VlmBadAnswer,
    VlmCacheMiss,
    VlmNotConfigured,
    VlmQuotaExhausted,
)
from protocol.messages import HealthRequest
from tests.vlm_gateway.fakes import (
    Scripted,
    gemini_error,
    gemini_ok,
    gemini_rate_limited,
    openai_error,
    openai_ok,
)
from tests.vlm_gateway.helpers import gateway, request


def test_gemini_answer_is_validated_and_accounted(fake_gemini, tmp_path):
    """A Gemini answer comes back parsed against the schema, with tokens, cost and backend."""
    gw = gateway(tmp_path, base_url=fake_gemini.base_url)
    reply = gw.generate(request())
    assert json.loads(reply.json) == {"object_id": 3}
    assert (reply.backend, reply.model, reply.cached) == (
        "gemini", "gemini-robotics-er-1.5-preview", False,
    )  # fmt: skip
    assert (reply.input_tokens, reply.output_tokens) == (300, 12)
    assert reply.cost_usd == pytest.approx((300 * 0.30 + 12 * 2.50) / 1e6)
    body = fake_gemini.calls[0].body
    assert body["generationConfig"]["responseMimeType"] == "application/json"
    assert body["generationConfig"]["responseJsonSchema"]["required"] == ["object_id"]
    assert body["contents"][0]["parts"][0]["inlineData"]["mime_type"] == "image/png"
    detail = gw.health(HealthRequest()).detail
    assert (detail["ready"], detail["provider_calls"], detail["input_tokens"]) == (
        "yes",
        "1",
        "300",
    )


def test_openai_answer_sends_data_url_and_json_schema(fake_openai, tmp_path):
    """The OpenAI-compatible backend sends the image as a data URL and the schema as
    response_format, and the answer is validated."""
    gw = gateway(tmp_path, "openai", fake_openai.base_url, model="local-vlm")
    reply = gw.generate(request())
    assert (json.loads(reply.json), reply.backend, reply.cost_usd) == (
        {"object_id": 3},
        "openai",
        0.0,
    )
    body = fake_openai.calls[0].body
    assert body["model"] == "local-vlm"
    assert body["messages"][1]["content"][0]["image_url"]["url"].startswith(
        "data:image/png;base64,"
    )
    assert body["response_format"]["json_schema"]["schema"]["required"] == ["object_id"]


def test_gemini_429_waits_for_the_retry_delay(fake_gemini, tmp_path):
    """A 429 with RetryInfo "0.8s" is retried, and not before 0.8 s have passed."""
    fake_gemini.script.append(
        Scripted(429, gemini_rate_limited("0.8s", "GenerateRequestsPerMinutePerProjectPerModel"))
    )
    reply = gateway(tmp_path, base_url=fake_gemini.base_url).generate(request())
    assert json.loads(reply.json) == {"object_id": 3}
    first, second = fake_gemini.calls
    assert second.t - first.t >= 0.8


def test_openai_429_honours_retry_after(fake_openai, tmp_path):
    """An OpenAI-compatible 429 with Retry-After: 1 is retried after at least 1 s."""
    fake_openai.script.append(Scripted(429, openai_error(429), {"Retry-After": "1"}))
    gateway(tmp_path, "openai", fake_openai.base_url, model="m").generate(request())
    first, second = fake_openai.calls
    assert second.t - first.t >= 1.0


def test_5xx_then_success(fake_openai, tmp_path):
    """Two 503s and a 500 are retried with backoff until the answer comes."""
    fake_openai.script += [Scripted(503, openai_error(503))] * 2 + [
        Scripted(500, openai_error(500))
    ]
    reply = gateway(tmp_path, "openai", fake_openai.base_url, model="m").generate(request())
    assert (len(fake_openai.calls), json.loads(reply.json)) == (4, {"object_id": 3})


def test_malformed_json_is_a_typed_error(fake_gemini, tmp_path):
    """An answer that is not JSON is VlmBadAnswer(problem=not_json) carrying the text."""
    fake_gemini.answer = "object 3, I think"
    with pytest.raises(VlmBadAnswer) as err:
        gateway(tmp_path, base_url=fake_gemini.base_url).generate(request())
    assert (err.value.evidence["problem"], err.value.evidence["text"]) == (
        "not_json", "object 3, I think",
    )  # fmt: skip


def test_off_schema_answer_names_the_violation(fake_gemini, tmp_path):
    """JSON off the schema is VlmBadAnswer(problem=off_schema) naming path and rule; it is
    not cached."""
    fake_gemini.answer = '{"object_id": "three"}'
    gw = gateway(tmp_path, base_url=fake_gemini.base_url)
    with pytest.raises(VlmBadAnswer) as err:
        gw.generate(request())
    assert err.value.evidence["problem"] == "off_schema"
    assert err.value.evidence["path"] == "$.object_id"
    assert "integer" in err.value.message
    assert len(gw.cache) == 0
    detail = gw.health(HealthRequest()).detail  # the provider billed the call all the same
    assert (detail["provider_calls"], detail["errors"], detail["output_tokens"]) == ("1", "1", "12")
    # ... and the error tells the asker what it cost, for its own accounts.
    assert err.value.evidence["output_tokens"] == 12 and err.value.evidence["input_tokens"] > 0


def test_daily_quota_fails_fast(fake_gemini, tmp_path):
    """A 429 with a per-day quota violation fails at once with VlmQuotaExhausted."""
    fake_gemini.script.append(Scripted(
        429, gemini_rate_limited("30s", "GenerateRequestsPerDayPerProjectPerModel-FreeTier")
    ))  # fmt: skip
    start = time.monotonic()
    with pytest.raises(VlmQuotaExhausted) as err:
        gateway(tmp_path, base_url=fake_gemini.base_url).generate(request())
    assert time.monotonic() - start < 5.0
    assert len(fake_gemini.calls) == 1
    assert err.value.evidence["quota_ids"] == ["GenerateRequestsPerDayPerProjectPerModel-FreeTier"]


def test_non_retryable_error_is_not_retried(fake_gemini, tmp_path):
    """A 400 from the provider is a VlmProviderError after exactly one call."""
    fake_gemini.script.append(Scripted(400, gemini_error(400, "INVALID_ARGUMENT")))
    with pytest.raises(Exception) as err:
        gateway(tmp_path, base_url=fake_gemini.base_url).generate(request())
    assert (type(err.value).__name__, len(fake_gemini.calls)) == ("VlmProviderError", 1)


def test_identical_concurrent_requests_share_one_call(fake_gemini, tmp_path):
    """Four identical requests in flight together make exactly one provider call."""
    fake_gemini.delay_s = 0.5
    gw = gateway(tmp_path, base_url=fake_gemini.base_url, concurrency=4)
    replies = []
    threads = [threading.Thread(target=lambda: replies.append(gw.generate(request())))
               for _ in range(4)]  # fmt: skip
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(fake_gemini.calls) == 1
    assert sorted(r.cached for r in replies) == [False, True, True, True]
    assert {r.json for r in replies} == {'{"object_id":3}'}


def test_cache_survives_a_restart(fake_gemini, tmp_path):
    """A new gateway on the same cache folder answers from the cache, with no provider call;
    deadline, episode and purpose are not part of the key."""
    gateway(tmp_path, base_url=fake_gemini.base_url).generate(request())
    again = gateway(tmp_path, base_url=fake_gemini.base_url)
    reply = again.generate(request(deadline_s=3.0, episode_id="e2", purpose="other"))
    assert (reply.cached, reply.cost_usd, reply.input_tokens) == (True, 0.0, 300)
    assert len(fake_gemini.calls) == 1
    again.generate(request(user="another prompt"))
    assert len(fake_gemini.calls) == 2


def test_replay_answers_recorded_and_refuses_the_rest(fake_gemini, tmp_path):
    """Replay answers what another backend recorded, and an unrecorded request is a
    VlmCacheMiss; an empty cache answers nothing."""
    with pytest.raises(VlmCacheMiss):
        gateway(tmp_path / "empty", "replay").generate(request())
    gateway(tmp_path, base_url=fake_gemini.base_url).generate(request())
    replay = gateway(tmp_path, "replay")
    assert replay.generate(request()).cached
    with pytest.raises(VlmCacheMiss) as err:
        replay.generate(request(user="never asked"))
    assert len(err.value.evidence["key"]) == 64
    assert "pass the recording's --vlm-model" not in err.value.message  # the model is there
    with pytest.raises(VlmCacheMiss) as err:
        replay.generate(request(model="another-model"))
    assert err.value.evidence["recorded_models"] == ["gemini-robotics-er-1.5-preview"]
    assert "pass the recording's --vlm-model" in err.value.message


def test_no_backend_is_reported_and_refused(tmp_path):
    """Without a backend the health says why and generate is VlmNotConfigured."""
    gw = gateway(tmp_path, "none")
    detail = gw.health(HealthRequest()).detail
    assert (detail["backend"], detail["ready"]) == ("none", "no")
    assert "--vlm-backend" in detail["why"]
    with pytest.raises(VlmNotConfigured):
        gw.generate(request())


def test_gemini_without_key_is_not_ready(tmp_path):
    """The gemini backend without an API key stays up, not ready, naming the variables."""
    from services.vlm_gateway.config import GatewayConfig
    from services.vlm_gateway.service import VlmGatewayService

    gw = VlmGatewayService(GatewayConfig(backend="gemini", cache_dir=tmp_path))
    detail = gw.health(HealthRequest()).detail
    assert (detail["ready"], detail["model"]) == ("no", "gemini-robotics-er-1.5-preview")
    assert "GEMINI_API_KEY" in detail["why"]


def test_slow_provider_ends_by_the_deadline(fake_gemini, tmp_path):
    """A provider slower than the deadline gives RequestTimeout before the deadline passes."""
    fake_gemini.delay_s = 3.0
    gw = gateway(tmp_path, base_url=fake_gemini.base_url)
    start = time.monotonic()
    with pytest.raises(RequestTimeout):
        gw.generate(request(deadline_s=0.8))
    assert time.monotonic() - start < 0.8


def test_bad_requests_are_invalid(tmp_path):
    """A bad schema, a negative temperature or a zero deadline is InvalidRequest."""
    gw = gateway(tmp_path, "replay")
    for bad in (
        request(response_schema="{not json"),
        request(response_schema='{"type": 5}'),
        request(temperature=-1.0),
        request(deadline_s=0.0),
    ):
        with pytest.raises(InvalidRequest):
            gw.generate(bad)


def test_fenced_json_is_accepted(fake_openai, tmp_path):
    """A JSON answer inside a Markdown code fence is accepted; the text is kept as given."""
    fake_openai.script.append(Scripted(200, openai_ok('```json\n{"object_id": 5}\n```')))
    reply = gateway(tmp_path, "openai", fake_openai.base_url, model="m").generate(request())
    assert (reply.json, reply.text.startswith("```")) == ('{"object_id":5}', True)


def test_free_text_request_has_no_json(fake_gemini, tmp_path):
    """A request without a schema gets the text and an empty json field."""
    fake_gemini.script.append(Scripted(200, gemini_ok("the red box")))
    reply = gateway(tmp_path, base_url=fake_gemini.base_url).generate(request(response_schema=""))
    assert (reply.text, reply.json) == ("the red box", "")
    assert "responseMimeType" not in fake_gemini.calls[0].body.get("generationConfig", {})


def test_gemini_5xx_then_success(fake_gemini, tmp_path):
    """A Gemini 503 UNAVAILABLE is retried and the next answer is returned."""
    fake_gemini.script.append(Scripted(503, gemini_error(503, "UNAVAILABLE")))
    reply = gateway(tmp_path, base_url=fake_gemini.base_url).generate(request())
    assert (len(fake_gemini.calls), json.loads(reply.json)) == (2, {"object_id": 3})


def test_openai_insufficient_quota_fails_fast(fake_openai, tmp_path):
    """An OpenAI 429 with code insufficient_quota is VlmQuotaExhausted after one call."""
    fake_openai.script.append(Scripted(429, openai_error(429, "insufficient_quota")))
    with pytest.raises(VlmQuotaExhausted):
        gateway(tmp_path, "openai", fake_openai.base_url, model="m").generate(request())
    assert len(fake_openai.calls) == 1
