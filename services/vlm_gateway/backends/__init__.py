"""Provider backends: one `Backend.generate` call is one attempt at one provider.

A backend turns a `Prompt` into the provider's request, and the provider's reply into an
`Answer`. It raises `services.vlm_gateway.retry.Transient` for failures worth another
attempt and a `TorcError` for the rest; it never retries itself (the SDKs' retries are off).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from protocol.messages.vlm import VlmImage
from services.vlm_gateway.config import BACKENDS, GatewayConfig

IMAGE_TOKENS = 258  # Gemini counts an image of <= 384 px a side as 258 tokens; larger tile


@dataclass(frozen=True)
class Prompt:
    """One call, as the gateway resolved it.

    Attributes:
        model: the model to ask.
        system: system instruction ("" for none).
        user: user text, sent after the images.
        images: the images, in order.
        schema: the answer's JSON schema, None for free text.
        temperature: sampling temperature.
    """

    model: str
    system: str
    user: str
    images: list[VlmImage]
    schema: dict[str, Any] | None
    temperature: float

    def estimated_input_tokens(self) -> int:
        """A rough prompt size for the tokens/min limit (4 characters a token)."""
        chars = len(self.system) + len(self.user) + (len(str(self.schema)) if self.schema else 0)
        return chars // 4 + IMAGE_TOKENS * len(self.images) + 1


@dataclass(frozen=True)
class Answer:
    """What the provider returned.

    Attributes:
        text: the answer text.
        input_tokens: provider-counted prompt tokens.
        output_tokens: provider-counted answer tokens (thinking included).
    """

    text: str
    input_tokens: int
    output_tokens: int


class Backend(Protocol):
    """A provider. `name` goes into replies and cache entries."""

    name: str

    def generate(self, prompt: Prompt, timeout_s: float) -> Answer:
        """One attempt, within `timeout_s` [s]."""
        ...


def open_backend(config: GatewayConfig, cache_path: Path) -> tuple[Backend | None, str]:
    """The backend `config` names, or (None, why there is none).

    Args:
        config: the gateway's settings.
        cache_path: the answer cache file (the replay backend's only source).
    """
    if config.backend == "none":
        return None, "no backend configured: start the gateway with --vlm-backend " + "|".join(
            b for b in BACKENDS if b != "none"
        )
    if config.backend == "replay":
        from services.vlm_gateway.backends.replay import ReplayBackend

        return ReplayBackend(cache_path), ""
    if config.backend == "gemini":
        if not config.api_key:
            return None, "the gemini backend needs GEMINI_API_KEY or GOOGLE_API_KEY"
        from services.vlm_gateway.backends.gemini import GeminiBackend

        return GeminiBackend(config.api_key, config.base_url), ""
    if not config.default_model:
        return None, "the openai backend needs --vlm-model NAME"
    if not config.api_key and not config.base_url:
        return None, "the openai backend needs OPENAI_API_KEY, or OPENAI_BASE_URL of a local server"
    from services.vlm_gateway.backends.openai_compat import OpenAICompatBackend

    return OpenAICompatBackend(config.api_key, config.base_url), ""
