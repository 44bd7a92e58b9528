"""The VLM gateway service. It holds its liveliness token and answers health requests.

Its backends (Gemini, OpenAI-compatible servers, replay-only), cache and rate limits
come with the VLM issue; until then it serves no generate endpoint, so a VLM policy
fails with `ServiceUnavailable` instead of receiving an invented answer.
"""

from __future__ import annotations

from protocol import keys as K
from services.common.service import Service


class VlmGatewayService(Service):
    """Gateway process with no provider backend configured."""

    name = K.VLM

    def health_detail(self) -> dict[str, str]:
        return {"backends": "none configured"}
