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

    def miss(self, key: str, model: str, recorded: dict[str, int] | None = None) -> VlmCacheMiss:
        """The error for a request whose answer was never recorded; `recorded` (model ->
        answers in the cache) names the models it does hold when `model` is not one."""
        recorded = recorded or {}
        other = (
            f"; the cache holds answers of {', '.join(sorted(recorded))}, not of {model!r}: "
            "pass the recording's --vlm-model"
            if recorded and model not in recorded
            else ""
        )
        return VlmCacheMiss(
            f"no recorded answer for this request in {self.cache_path} (replay answers only "
            "what a run with --vlm-backend gemini or openai recorded; import one with "
            f"`torc vlm cache import FILE`){other}",
            key=key, model=model, cache=str(self.cache_path), recorded_models=sorted(recorded),
        )  # fmt: skip
