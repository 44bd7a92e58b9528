"""The replay backend: answers only from the cache, never from a provider.

Used to rerun a recorded benchmark or demo offline (`torc vlm cache import FILE`, then
``--vlm-backend replay``). A request with no recorded answer is a `VlmCacheMiss`.
"""

from __future__ import annotations

from pathlib import Path

from protocol.errors import VlmCacheMiss
from services.vlm_gateway.backends import Answer, Prompt


class ReplayBackend:
    """Recorded answers only.

    Args:
        cache_path: the cache file the answers come from (named in errors).
    """

    name = "replay"

    def __init__(self, cache_path: Path) -> None:
        self.cache_path = cache_path

    def generate(self, prompt: Prompt, timeout_s: float) -> Answer:
        """Never answers: the gateway looked in the cache already."""
        raise self.miss("", prompt.model)

    def miss(self, key: str, model: str) -> VlmCacheMiss:
        """The error for a request whose answer was never recorded."""
        return VlmCacheMiss(
            f"no recorded answer for this request in {self.cache_path} (replay answers only "
            "what a run with --vlm-backend gemini or openai recorded; import one with "
            "`torc vlm cache import FILE`)",
            key=key, model=model, cache=str(self.cache_path),
        )  # fmt: skip
