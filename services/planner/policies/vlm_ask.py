"""Asking the VLM gateway for one choice: the request, the answer's parsing, re-asks, usage.

An answer that does not parse against the policy's answer type (or that the gateway's schema
check refused) is retried up to `max_retries` times; one that parses but names an object
that cannot be used (unknown, not graspable) is re-asked up to `max_reasks` times, and every
follow-up prompt lists what was wrong with the earlier answers. All calls of one choice share
a time budget below the executive's select timeout.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import msgspec

from protocol import keys as K
from protocol import messages as m
from protocol.errors import (
    ConfigError,
    DecodeError,
    PlanningFailed,
    RequestTimeout,
    ServiceUnavailable,
    TorcError,
    VlmBadAnswer,
)
from services.planner.policies.base import PolicyService
from services.planner.policies.prompt import Prompt

A = TypeVar("A")
TRANSPORT_MARGIN_S = 2.0  # bus timeout beyond the gateway's own deadline [s]


@dataclass(frozen=True)
class VlmPolicyConfig:
    """Settings of a VLM policy."""

    model: str = ""  # "" = the gateway's configured model
    temperature: float = 0.0  # deterministic answers for benchmarks (torc's choice)
    call_deadline_s: float = 30.0  # one gateway request [s]; remote models take ~5-20 s
    # All calls of one choice [s]; below the executive's 60 s select timeout.
    select_budget_s: float = 50.0
    max_retries: int = 2  # extra calls after an unparsable or off-schema answer
    max_reasks: int = 3  # extra calls after an unknown or unusable object id
    # Readiness probe of the gateway [s]: inside our own health reply, which `torc status`
    # waits 1 s for; a local or LAN gateway answers in milliseconds.
    health_timeout_s: float = 0.5
    fallback: str = ""  # policy that chooses when the VLM fails ("" = the step fails)

    def __post_init__(self) -> None:
        if not self.temperature >= 0.0:
            raise ConfigError("temperature must be >= 0", got=self.temperature)
        if not 0.0 < self.call_deadline_s <= self.select_budget_s:
            raise ConfigError(
                "need 0 < call_deadline_s <= select_budget_s",
                call_deadline_s=self.call_deadline_s,
                select_budget_s=self.select_budget_s,
            )
        if self.max_retries < 0 or self.max_reasks < 0:
            raise ConfigError(
                "max_retries and max_reasks must be >= 0",
                max_retries=self.max_retries,
                max_reasks=self.max_reasks,
            )
        if not self.health_timeout_s > 0.0:
            raise ConfigError("health_timeout_s must be > 0", got=self.health_timeout_s)
        if self.fallback and self.fallback not in FALLBACKS:
            raise ConfigError(f"unknown fallback policy {self.fallback!r}", valid=list(FALLBACKS))


def _random() -> PolicyService:
    from services.planner.policies.random import RandomPolicy

    return RandomPolicy()


def _dg_select() -> PolicyService:
    from services.planner.policies.dg_select import DgSelectPolicy

    return DgSelectPolicy()


FALLBACKS: dict[str, Callable[[], PolicyService]] = {"random": _random, "dg_select": _dg_select}


class VlmFailed(Exception):
    """The VLM gave no usable answer; `cause` is the gateway's error, if one ended it."""

    def __init__(self, detail: str, cause: TorcError | None = None) -> None:
        super().__init__(detail)
        self.detail, self.cause = detail, cause

    def as_error(self, policy: str, usage: m.VlmUsage) -> TorcError:
        """The typed error of the step: the gateway's class for an infrastructure failure
        (so the episode ends "service_error"), else `PlanningFailed`."""
        cls = (
            type(self.cause)
            if isinstance(self.cause, ServiceUnavailable | RequestTimeout)
            else None
        )
        return (cls or PlanningFailed)(
            f"{policy}: {self.detail}", vlm_calls=usage.calls, policy=policy
        )


class Tally:
    """VLM usage summed over the calls of one choice."""

    def __init__(self) -> None:
        self.usage = m.VlmUsage()

    def add_call(self, reply: m.VlmReply | None, evidence: dict | None = None) -> None:
        """Count one gateway request; `reply` None when it brought no answer, with the
        tokens and cost the gateway reports in a failed answer's `evidence`."""
        if reply is None:
            e = evidence or {}
            self.usage = self.usage.plus(
                m.VlmUsage(
                    calls=1,
                    input_tokens=int(e.get("input_tokens", 0)),
                    output_tokens=int(e.get("output_tokens", 0)),
                    cost_usd=float(e.get("cost_usd", 0.0)),
                )
            )
            return
        self.usage = self.usage.plus(
            m.VlmUsage(
                calls=1,
                cached=int(reply.cached),
                input_tokens=reply.input_tokens,
                output_tokens=reply.output_tokens,
                latency_s=reply.latency_s,
                cost_usd=reply.cost_usd,
                backend=reply.backend,
                model=reply.model,
            )
        )


def parse_answer(reply: m.VlmReply, answer_type: type[A]) -> A:
    """The reply's JSON (its validated `json`, else its `text` less code fences) as `answer_type`.

    Raises:
        DecodeError: the text is not JSON or does not match the answer type (names the field).
    """
    text = (reply.json or reply.text).strip()
    if text.startswith("```"):
        text = text.strip("`").removeprefix("json").strip()
    try:
        return msgspec.json.decode(text, type=answer_type)
    except msgspec.ValidationError as exc:
        raise DecodeError(f"answer does not match the schema: {exc}") from None
    except msgspec.DecodeError as exc:
        raise DecodeError(f"answer is not JSON: {exc}") from None


class Gateway:
    """The VLM gateway as a policy calls it over the bus.

    Args:
        client: the bus (`call(key, request, reply_type, timeout_s)`).
        ns: the cell's namespace.
    """

    def __init__(self, client: Any, ns: str) -> None:
        self.client = client
        self.keys = K.Keys(ns)

    def generate(self, request: m.VlmRequest) -> m.VlmReply:
        key = self.keys.endpoint(K.VLM, K.VLM_GENERATE)
        return self.client.call(key, request, m.VlmReply, request.deadline_s + TRANSPORT_MARGIN_S)

    def unready_reason(self, timeout_s: float) -> str:
        """Why the gateway cannot answer ("" when its health says ready with a backend)."""
        try:
            health = self.client.call(
                self.keys.endpoint(K.VLM, K.HEALTH), m.HealthRequest(), m.HealthReply, timeout_s
            )
        except TorcError as exc:
            return f"the VLM gateway does not answer its health request: {exc}"
        detail = health.detail
        backend = detail.get("backend", "none") or "none"
        if detail.get("ready") != "yes" or backend == "none":
            why = detail.get("why") or "no reason given"
            return f"the VLM gateway is not ready (backend {backend!r}): {why}"
        return ""


class Consultation:
    """The calls of one choice: ask, check, re-ask with the reasons, within the time budget."""

    def __init__(
        self, gateway: Gateway, config: VlmPolicyConfig, prompt: Prompt, request: m.SelectRequest
    ) -> None:
        self.gateway, self.config, self.prompt, self.request = gateway, config, prompt, request
        self.tally = Tally()
        self.deadline = time.monotonic() + config.select_budget_s

    def ask(self, user: str, answer_type: type[A], check: Callable[[A], str]) -> A:
        """The first answer that parses and passes `check` (which returns "" or a problem).

        Raises:
            VlmFailed: retries or re-asks exhausted, the budget spent, or a gateway error.
        """
        cfg = self.config
        problems: list[str] = []
        bad_format = bad_choice = 0
        while True:
            try:
                reply = self._call(self._with_feedback(user, problems), len(problems))
                answer = parse_answer(reply, answer_type)
            except (DecodeError, VlmBadAnswer) as exc:  # ours, or the gateway's schema check
                bad_format += 1
                problems.append(f"it was not valid JSON for the schema ({exc.message})")
                if bad_format > cfg.max_retries:
                    raise VlmFailed(f"{bad_format} unusable answers: {problems}") from None
                continue
            problem = check(answer)
            if not problem:
                return answer
            bad_choice += 1
            problems.append(problem)
            if bad_choice > cfg.max_reasks:
                raise VlmFailed(f"no usable choice after {bad_choice} answers: {problems}")

    def _with_feedback(self, user: str, problems: list[str]) -> str:
        if not problems:
            return user
        lines = "\n".join(f"- answer {i + 1}: {p}" for i, p in enumerate(problems))
        return f"{user}\n\nYour previous answers could not be used:\n{lines}\nAnswer again."

    def _call(self, user: str, attempt: int) -> m.VlmReply:
        left = self.deadline - time.monotonic() - TRANSPORT_MARGIN_S
        if left < 1.0:
            raise VlmFailed(f"time budget of {self.config.select_budget_s:g} s spent")
        r = self.request
        request = m.VlmRequest(
            model=self.config.model,
            system=self.prompt.system,
            user=user,
            images=[m.VlmImage(media_type="image/png", data=r.labelled_png)],
            response_schema=self.prompt.schema,
            temperature=self.config.temperature,
            deadline_s=min(self.config.call_deadline_s, left),
            episode_id=r.episode_id,
            purpose=f"{self.prompt.name} step {r.step} attempt {attempt + 1}",
        )
        try:
            reply = self.gateway.generate(request)
        except VlmBadAnswer as exc:
            self.tally.add_call(None, exc.evidence)  # the provider billed it
            raise  # an answer that failed validation: `ask` retries it
        except DecodeError:
            self.tally.add_call(None)
            raise
        except TorcError as exc:
            self.tally.add_call(None)
            raise VlmFailed(f"VLM gateway failed: {exc}", exc) from exc
        self.tally.add_call(reply)
        return reply
