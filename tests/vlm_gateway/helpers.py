"""Requests and gateways for the VLM gateway tests."""

from __future__ import annotations

from pathlib import Path

from protocol.messages.vlm import VlmImage, VlmRequest
from services.vlm_gateway.config import GatewayConfig, RateLimits, RetryPolicy
from services.vlm_gateway.service import VlmGatewayService

SCHEMA = (
    '{"type": "object", "properties": {"object_id": {"type": "integer"}}, '
    '"required": ["object_id"]}'
)
PNG = b"\x89PNG\r\n\x1a\n fake image bytes"
FAST_RETRY = RetryPolicy(max_attempts=4, base_delay_s=0.05, max_delay_s=0.2)


def request(user: str = "Which object blocks the target?", **overrides) -> VlmRequest:
    """A request with one image and the object-id schema."""
    fields = dict(
        model="", system="You pick objects.", user=user,
        images=[VlmImage(media_type="image/png", data=PNG)], response_schema=SCHEMA,
        temperature=0.0, deadline_s=10.0, episode_id="e1", purpose="test",
    )  # fmt: skip
    fields.update(overrides)
    return VlmRequest(**fields)


def gateway(
    cache: Path, backend: str = "gemini", base_url: str = "", model: str = "", **limits
) -> VlmGatewayService:
    """A gateway on `cache` whose backend talks to `base_url`, with fast retries."""
    config = GatewayConfig(
        backend=backend, model=model, cache_dir=cache, base_url=base_url,
        api_key="test-key" if backend == "gemini" else "",
        limits=RateLimits(**limits), retry=FAST_RETRY,
    )  # fmt: skip
    return VlmGatewayService(config)
