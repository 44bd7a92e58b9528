"""The Gemini API backend (google-genai), for Gemini Robotics-ER and the other Gemini models.

One `generate_content` call per attempt, with the SDK's retries off (``attempts=1``): the
gateway's retry loop owns retries. A 429 with a per-day quota violation in its
``google.rpc.QuotaFailure`` details fails fast; other 429s, 5xx and timeouts are
`Transient`, with the delay of the ``google.rpc.RetryInfo`` detail when there is one.
"""

from __future__ import annotations

import re
from typing import Any

import httpx2
from google import genai
from google.genai import errors as genai_errors
from google.genai import types

from protocol.errors import VlmBadAnswer, VlmProviderError, VlmQuotaExhausted
from services.vlm_gateway.backends import Answer, Prompt
from services.vlm_gateway.retry import Transient

API_VERSION = "v1beta"  # the Robotics-ER preview and JSON-schema output are served on v1beta
RETRY_INFO = "type.googleapis.com/google.rpc.RetryInfo"
QUOTA_FAILURE = "type.googleapis.com/google.rpc.QuotaFailure"
_NO_SDK_RETRY = types.HttpRetryOptions(attempts=1)
_SECONDS = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?)s\s*$")


class GeminiBackend:
    """Gemini API (`generativelanguage.googleapis.com`, or `base_url`).

    Args:
        api_key: the Gemini API key.
        base_url: endpoint ("" = Google's).
    """

    name = "gemini"

    def __init__(self, api_key: str, base_url: str = "") -> None:
        options = types.HttpOptions(
            base_url=base_url or None, api_version=API_VERSION, retry_options=_NO_SDK_RETRY
        )
        self._client = genai.Client(api_key=api_key, vertexai=False, http_options=options)

    def generate(self, prompt: Prompt, timeout_s: float) -> Answer:
        """One `generateContent` call within `timeout_s` [s]."""
        parts: list[Any] = [
            types.Part.from_bytes(data=im.data, mime_type=im.media_type) for im in prompt.images
        ]
        parts.append(types.Part.from_text(text=prompt.user))
        config = types.GenerateContentConfig(
            system_instruction=prompt.system or None,
            temperature=prompt.temperature,
            response_mime_type="application/json" if prompt.schema is not None else None,
            response_json_schema=prompt.schema,
            http_options=types.HttpOptions(
                timeout=max(1, int(timeout_s * 1000)), retry_options=_NO_SDK_RETRY
            ),
        )
        try:
            response = self._client.models.generate_content(
                model=prompt.model, contents=[types.Content(role="user", parts=parts)],
                config=config,
            )  # fmt: skip
        except genai_errors.APIError as exc:
            raise classify(exc) from exc
        except (httpx2.TimeoutException, httpx2.TransportError) as exc:
            raise Transient(f"{type(exc).__name__}: {exc}") from exc
        text = response.text
        if not text:
            reason = [str(c.finish_reason) for c in response.candidates or []]
            feedback = response.prompt_feedback
            raise VlmBadAnswer(
                "the model returned no text", problem="empty", finish_reasons=reason,
                block_reason=str(feedback.block_reason) if feedback else "", text="",
            )  # fmt: skip
        usage = response.usage_metadata
        return Answer(
            text=text,
            input_tokens=(usage.prompt_token_count or 0) if usage else 0,
            output_tokens=((usage.candidates_token_count or 0) + (usage.thoughts_token_count or 0))
            if usage
            else 0,
        )


def _details(exc: genai_errors.APIError) -> list[dict[str, Any]]:
    body = exc.details if isinstance(exc.details, dict) else {}
    error = body.get("error", body)
    details = error.get("details") if isinstance(error, dict) else None
    return [d for d in details if isinstance(d, dict)] if isinstance(details, list) else []


def retry_delay_s(exc: genai_errors.APIError) -> float | None:
    """The ``RetryInfo.retryDelay`` of an error ("17s" -> 17.0), None when absent."""
    for d in _details(exc):
        if d.get("@type") == RETRY_INFO:
            match = _SECONDS.match(str(d.get("retryDelay", "")))
            if match:
                return float(match.group(1))
    return None


def daily_quota(exc: genai_errors.APIError) -> list[str]:
    """The per-day quota ids an error names as violated (empty when none)."""
    ids = []
    for d in _details(exc):
        if d.get("@type") != QUOTA_FAILURE:
            continue
        for v in d.get("violations") or []:
            quota = str(v.get("quotaId", "")) if isinstance(v, dict) else ""
            if "perday" in quota.lower():
                ids.append(quota)
    return ids


def classify(exc: genai_errors.APIError) -> Exception:
    """The gateway's reading of a Gemini API error."""
    text = f"Gemini API {exc.code} {exc.status}: {exc.message}"
    if exc.code == 429:
        per_day = daily_quota(exc)
        if per_day:
            return VlmQuotaExhausted(
                f"{text}; the daily quota is spent, retry after it resets",
                quota_ids=per_day, retry_delay_s=retry_delay_s(exc),
            )  # fmt: skip
        return Transient(text, retry_delay_s(exc))
    if exc.code in (408, 500, 502, 503, 504) or exc.code >= 500:
        return Transient(text, retry_delay_s(exc))
    return VlmProviderError(text, status=exc.code, provider_status=str(exc.status))
