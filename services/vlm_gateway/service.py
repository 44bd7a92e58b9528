"""The VLM gateway: the only process that talks to a vision-language model provider.

`generate` checks the request, answers from the cache when it can, else joins an identical
call in flight or makes one (rate-limited, retried, within the request's deadline), checks
the answer against the schema, records it and says what it cost. With no usable backend the
gateway stays up, says why in its health (``ready: no``) and refuses `generate` with
`VlmNotConfigured`.
"""

from __future__ import annotations

import math
import time

from protocol import keys as K
from protocol.errors import (
    InvalidRequest,
    RequestTimeout,
    TorcError,
    VlmBadAnswer,
    VlmNotConfigured,
)
from protocol.messages.vlm import VlmReply, VlmRequest
from services.common.service import Endpoint, Service
from services.vlm_gateway.accounting import Accounts, cost_usd
from services.vlm_gateway.answer import checked_json, parse_schema
from services.vlm_gateway.backends import Backend, Prompt, open_backend
from services.vlm_gateway.backends.replay import ReplayBackend
from services.vlm_gateway.cache import AnswerCache, Entry, cache_key, now_unix_s, request_summary
from services.vlm_gateway.coalesce import Coalescer
from services.vlm_gateway.config import GatewayConfig
from services.vlm_gateway.limiter import RateLimiter
from services.vlm_gateway.retry import REPLY_RESERVE_S, with_retries


class VlmGatewayService(Service):
    """One backend, its cache, limits and accounts.

    Args:
        config: the gateway's settings.
        instance: instance id.
        backend: a backend to use instead of the one `config` names (tests).
    """

    name = K.VLM
    workers = 8  # identical requests must be in flight together to share one call

    def __init__(
        self, config: GatewayConfig, instance: str = "0", backend: Backend | None = None
    ) -> None:
        super().__init__(instance)
        self.config = config
        self.cache = AnswerCache(config.cache_dir)
        if backend is not None:
            self.backend: Backend | None
            self.backend, self.why = backend, ""
        else:
            self.backend, self.why = open_backend(config, self.cache.path)
        self.limiter = RateLimiter(config.limits)
        self.accounts = Accounts()
        self._flights: Coalescer[Entry] = Coalescer()

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.VLM_GENERATE, VlmRequest, self.generate)]

    def health_detail(self) -> dict[str, str]:
        return {
            "backend": self.backend.name if self.backend is not None else "none",
            "model": self.config.default_model,
            "ready": "yes" if self.backend is not None else "no",
            "why": self.why,
            "cache": str(self.cache.path),
            "cache_entries": str(len(self.cache)),
            **self.accounts.detail(),
        }

    def generate(self, request: VlmRequest) -> VlmReply:
        """Answer one model request, or raise a typed error before its deadline.

        Raises:
            InvalidRequest: a bad deadline, temperature or schema, or no model to ask.
            VlmNotConfigured: the gateway has no backend.
            VlmCacheMiss: replay backend, answer never recorded.
            VlmBadAnswer: the answer is not JSON or breaks the schema.
            VlmQuotaExhausted: the provider's daily quota is spent.
            VlmProviderError: the provider refused, or failed every attempt.
            RequestTimeout: the deadline came first.
        """
        start = time.monotonic()
        self.accounts.add(requests=1)
        try:
            return self._generate(request, start)
        except TorcError:
            self.accounts.add(errors=1)
            raise

    def _generate(self, request: VlmRequest, start: float) -> VlmReply:
        if not (math.isfinite(request.deadline_s) and request.deadline_s > 0.0):
            raise InvalidRequest("deadline_s must be > 0 [s]", deadline_s=request.deadline_s)
        if not (math.isfinite(request.temperature) and request.temperature >= 0.0):
            raise InvalidRequest("temperature must be >= 0", temperature=request.temperature)
        deadline = start + request.deadline_s
        schema = parse_schema(request.response_schema)
        if self.backend is None:
            raise VlmNotConfigured(f"the VLM gateway cannot answer: {self.why}", why=self.why)
        model = request.model or self.config.default_model
        if not model:
            raise InvalidRequest("the request names no model and the gateway has no default")
        prompt = Prompt(
            model, request.system, request.user, list(request.images), schema, request.temperature
        )
        summary = request_summary(
            model, prompt.system, prompt.user, prompt.images, schema, prompt.temperature
        )
        key = cache_key(summary)
        entry = self.cache.get(key)
        shared = entry is not None
        if entry is None:
            if isinstance(self.backend, ReplayBackend):
                raise self.backend.miss(key, model, self.cache.stats()["per_model"])
            entry, shared = self._flights.run(
                key, lambda: self._call(prompt, key, summary, deadline),
                deadline - REPLY_RESERVE_S - time.monotonic(),
            )  # fmt: skip
            if shared:
                self.accounts.add(coalesced=1)
        else:
            self.accounts.add(cache_hits=1)
        cost = 0.0 if shared else cost_usd(entry.model, entry.input_tokens, entry.output_tokens)
        if not shared:  # the provider answered (and billed) this request, valid or not
            self.accounts.add(
                provider_calls=1, input_tokens=entry.input_tokens,
                output_tokens=entry.output_tokens, cost_usd=cost,
                provider_s=entry.provider_latency_s,
            )  # fmt: skip
        try:
            answer_json = checked_json(entry.text, schema)
        except VlmBadAnswer as exc:  # billed all the same: the asker's accounts need it
            exc.evidence.update(
                input_tokens=0 if shared else entry.input_tokens,
                output_tokens=0 if shared else entry.output_tokens, cost_usd=cost,
            )  # fmt: skip
            raise
        if not shared:
            self.cache.put(entry)  # only answers that passed the schema are recorded
        if time.monotonic() > deadline:
            raise RequestTimeout(
                f"the answer came {time.monotonic() - deadline:.2f} s after the deadline",
                deadline_s=request.deadline_s,
            )  # fmt: skip
        return VlmReply(
            text=entry.text,
            json=answer_json,
            backend=self.backend.name,
            model=entry.model,
            cached=shared,
            input_tokens=entry.input_tokens,
            output_tokens=entry.output_tokens,
            latency_s=time.monotonic() - start,
            provider_latency_s=entry.provider_latency_s,
            cost_usd=cost,
        )

    def _call(self, prompt: Prompt, key: str, summary: dict, deadline: float) -> Entry:
        """One provider answer as a cache entry, not yet stored. The call holds one
        rate-limiter slot for all its attempts; retries wait as the provider asks."""
        backend = self.backend
        if backend is None:
            raise VlmNotConfigured(self.why, why=self.why)
        estimate = prompt.estimated_input_tokens()
        with self.limiter.slot(estimate, deadline) as slot:
            began = time.monotonic()
            answer = with_retries(
                lambda timeout_s: backend.generate(prompt, timeout_s), deadline,
                self.config.retry, f"{backend.name} {prompt.model}",
                abandoned=self.limiter.hold_until_done,
            )  # fmt: skip
            slot.tokens = answer.input_tokens + answer.output_tokens or estimate
        return Entry(
            key=key, model=prompt.model, backend=backend.name, text=answer.text,
            input_tokens=answer.input_tokens, output_tokens=answer.output_tokens,
            provider_latency_s=time.monotonic() - began, created_unix_s=now_unix_s(),
            request=summary,
        )  # fmt: skip

    def close(self) -> None:
        self.cache.close()
