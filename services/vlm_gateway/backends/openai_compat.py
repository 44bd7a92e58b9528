"""The OpenAI-compatible backend: any chat-completions server that takes images (OpenAI,
vLLM, llama.cpp, Ollama, LM Studio) through the openai client.

Images go as base64 data URLs before the user text; a schema goes as
``response_format={"type": "json_schema", ...}``. The client's retries are off
(``max_retries=0``). 429 and 5xx are `Transient` with the ``Retry-After`` (or
``retry-after-ms``) delay; a 429 whose code is ``insufficient_quota`` fails fast.
"""

from __future__ import annotations

import base64
import email.utils
import time
from typing import Any

import openai

from protocol.errors import VlmBadAnswer, VlmProviderError, VlmQuotaExhausted
from services.vlm_gateway.backends import Answer, Prompt
from services.vlm_gateway.retry import Transient

KEYLESS = "unused"  # what the client sends to a local server that asks for no key


class OpenAICompatBackend:
    """A chat-completions endpoint.

    Args:
        api_key: bearer key ("" for a local server that needs none).
        base_url: endpoint ("" = api.openai.com).
    """

    name = "openai"

    def __init__(self, api_key: str, base_url: str = "") -> None:
        self._client = openai.OpenAI(
            api_key=api_key or KEYLESS, base_url=base_url or None, max_retries=0
        )

    def generate(self, prompt: Prompt, timeout_s: float) -> Answer:
        """One chat-completions call within `timeout_s` [s]."""
        content: list[dict[str, Any]] = [
            {"type": "image_url", "image_url": {"url": _data_url(im.media_type, im.data)}}
            for im in prompt.images
        ]
        content.append({"type": "text", "text": prompt.user})
        messages: list[dict[str, Any]] = []
        if prompt.system:
            messages.append({"role": "system", "content": prompt.system})
        messages.append({"role": "user", "content": content})
        extra: dict[str, Any] = {}
        if prompt.schema is not None:
            extra["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": "answer", "schema": prompt.schema},
            }
        try:
            completion = self._client.chat.completions.create(
                model=prompt.model, messages=messages,  # type: ignore[arg-type]
                temperature=prompt.temperature, timeout=timeout_s, **extra,
            )  # fmt: skip
        except openai.APIStatusError as exc:
            raise classify(exc) from exc
        except (openai.APITimeoutError, openai.APIConnectionError) as exc:
            raise Transient(f"{type(exc).__name__}: {exc}") from exc
        if not completion.choices or not completion.choices[0].message.content:
            reason = completion.choices[0].finish_reason if completion.choices else "no choices"
            raise VlmBadAnswer(
                "the model returned no text", problem="empty", finish_reason=str(reason), text=""
            )
        usage = completion.usage
        return Answer(
            text=completion.choices[0].message.content,
            input_tokens=usage.prompt_tokens if usage else 0,
            output_tokens=usage.completion_tokens if usage else 0,
        )


def _data_url(media_type: str, data: bytes) -> str:
    return f"data:{media_type};base64,{base64.b64encode(data).decode('ascii')}"


def retry_after_s(headers: Any, now: float | None = None) -> float | None:
    """The delay a response asks for: ``retry-after-ms``, else ``Retry-After`` in seconds or
    as an HTTP date; None when neither is there or readable."""
    ms = headers.get("retry-after-ms")
    if ms is not None:
        try:
            return max(float(ms) / 1000.0, 0.0)
        except ValueError:
            pass
    value = headers.get("retry-after")
    if value is None:
        return None
    try:
        return max(float(value), 0.0)
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value).timestamp()
    except (TypeError, ValueError):
        return None
    return max(when - (time.time() if now is None else now), 0.0)


def classify(exc: openai.APIStatusError) -> Exception:
    """The gateway's reading of an HTTP error from a chat-completions server."""
    status = exc.status_code
    text = f"chat-completions {status}: {exc.message}"
    code = exc.code if isinstance(exc.code, str) else ""
    if status == 429 and code == "insufficient_quota":
        return VlmQuotaExhausted(f"{text}; the account's quota is spent", provider_code=code)
    if status in (408, 409, 429) or status >= 500:
        return Transient(text, retry_after_s(exc.response.headers))
    return VlmProviderError(text, status=status, provider_code=code)
