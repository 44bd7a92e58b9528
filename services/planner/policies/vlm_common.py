"""The base of the VLM policy services: readiness, fallback, flags and prompt wording.

A VLM policy sends the labelled image (`SelectRequest.labelled_png`) and its prompt to the
VLM gateway through a `vlm_ask.Consultation`. When the VLM fails (answers unusable, gateway
error, time budget spent) the step fails with the reason, or the policy named by
`--fallback` chooses and the reply says so (`SelectReply.fallback`). A policy is ready only
when the gateway's health says it has a backend (`unready_reason`).
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from protocol import messages as m
from protocol.errors import InvalidRequest, ServiceUnavailable
from services.planner.policies.base import Choice, PolicyService
from services.planner.policies.prompt import load_prompt
from services.planner.policies.vlm_ask import (
    FALLBACKS,
    Consultation,
    Gateway,
    VlmFailed,
    VlmPolicyConfig,
)


class VlmPolicyService(PolicyService):
    """Base of the VLM policies: subclasses set `policy`, `prompt_name` and `decide`.

    Args:
        instance: instance id.
        ns: the cell's namespace (the gateway's keys).
        config: VLM policy settings.
        client: the bus; normally given by the runtime through `on_connect`.
    """

    prompt_name = ""
    workers = 2  # health (a readiness probe) stays answerable while a choice waits on the VLM

    def __init__(
        self,
        instance: str = "0",
        ns: str = "cell0",
        config: VlmPolicyConfig | None = None,
        client: Any = None,
    ) -> None:
        super().__init__(instance)
        self.config = config or VlmPolicyConfig()
        self.prompt = load_prompt(self.prompt_name)
        self.ns = ns
        self.gateway = Gateway(client, ns) if client is not None else None
        self.fallback = FALLBACKS[self.config.fallback]() if self.config.fallback else None

    def on_connect(self, client: Any) -> None:
        self.gateway = Gateway(client, self.ns)

    def unready_reason(self) -> str:
        if self.gateway is None:
            return "not connected to the bus, so no VLM gateway to ask"
        return self.gateway.unready_reason(self.config.health_timeout_s)

    def health_detail(self) -> dict[str, str]:
        detail = super().health_detail()
        return {**detail, "prompt": self.prompt.name, "fallback": self.config.fallback or "none"}

    def decide(self, request: m.SelectRequest, vlm: Consultation) -> Choice:
        """The choice for `request`, asking the VLM through `vlm`; raises `VlmFailed`."""
        raise NotImplementedError

    def choose(self, request: m.SelectRequest) -> Choice:
        if not request.labelled_png:
            raise InvalidRequest(
                f"policy {self.policy!r} needs SelectRequest.labelled_png; the executive sends "
                "it to the policies in ExecutiveConfig.image_policies",
                policy=self.policy,
            )
        if self.gateway is None:
            raise ServiceUnavailable(f"policy {self.policy!r} is not connected to the bus")
        vlm = Consultation(self.gateway, self.config, self.prompt, request)
        try:
            choice = self.decide(request, vlm)
        except VlmFailed as failure:
            usage = vlm.tally.usage
            if self.fallback is None:
                raise failure.as_error(self.policy, usage) from failure.cause
            answer = self.fallback.choose(request)
            backup = answer if isinstance(answer, Choice) else Choice(*answer)
            name = self.config.fallback
            rationale = f"VLM failed ({failure.detail}); fallback {name}: {backup.rationale}"
            return dataclasses.replace(backup, rationale=rationale, vlm=usage, fallback=name)
        return dataclasses.replace(choice, vlm=vlm.tally.usage)


def add_vlm_args(parser: argparse.ArgumentParser) -> None:
    """The flags of every VLM policy service."""
    d = VlmPolicyConfig()
    parser.add_argument("--model", default=d.model, help="model id ('' = gateway default)")
    parser.add_argument("--temperature", type=float, default=d.temperature)
    parser.add_argument("--call-deadline-s", type=float, default=d.call_deadline_s)
    parser.add_argument("--select-budget-s", type=float, default=d.select_budget_s)
    parser.add_argument("--max-retries", type=int, default=d.max_retries)
    parser.add_argument("--max-reasks", type=int, default=d.max_reasks)
    parser.add_argument(
        "--fallback",
        default="",
        help=f"policy that chooses when the VLM fails ({', '.join(FALLBACKS)}; "
        "default: none, the step fails)",
    )


def config_from_args(args: argparse.Namespace) -> VlmPolicyConfig:
    return VlmPolicyConfig(
        model=args.model,
        temperature=args.temperature,
        call_deadline_s=args.call_deadline_s,
        select_budget_s=args.select_budget_s,
        max_retries=args.max_retries,
        max_reasks=args.max_reasks,
        fallback=args.fallback,
    )


def object_list(ids: list[int]) -> str:
    """ "1, 4, 7" (or "none")."""
    return ", ".join(str(i) for i in ids) or "none"


def target_status(request: m.SelectRequest) -> str:
    """The prompt line saying whether and under which id the target is seen."""
    if request.target_visible:
        return f"The target is visible in the image as object {request.target_id}."
    return "The target is not visible: it is hidden behind or under other objects."
