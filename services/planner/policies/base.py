"""Base of a selection policy service: validates the request and the policy's choice."""

from __future__ import annotations

from dataclasses import dataclass, field

from protocol import keys as K
from protocol import messages as m
from protocol.errors import InvalidRequest, TorcError
from services.common.service import Endpoint, Service


@dataclass(frozen=True)
class Choice:
    """A policy's answer with what it was decided on.

    Attributes:
        object_id: the chosen object.
        rationale: why, for logs and step pictures.
        graph: the dependency graph the choice was made on (graph-based policies).
        path: the path from the target to the choice that decided it.
        vlm: the vision-language model calls behind the choice (VLM policies).
        fallback: the fallback policy that chose after the VLM failed ("" if none).
    """

    object_id: int
    rationale: str
    graph: tuple[m.GraphEdge, ...] = ()
    path: tuple[int, ...] = ()
    vlm: m.VlmUsage = field(default_factory=m.VlmUsage)
    fallback: str = ""


class PolicyService(Service):
    """A policy answers `select` with one of the request's candidates.

    Subclasses set `policy` and implement `choose`.
    """

    policy: str = ""

    def __init__(self, instance: str = "0") -> None:
        super().__init__(instance)
        self.name = K.policy_service(self.policy)  # type: ignore[misc]  # set per policy

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.POLICY_SELECT, m.SelectRequest, self.select)]

    def unready_reason(self) -> str:
        """Why the policy cannot answer now ("" when it can), e.g. no API key and no cache.

        Benchmarks read it from the health reply and skip the policy with this message.
        """
        return ""

    def health_detail(self) -> dict[str, str]:
        why = self.unready_reason()
        return {"ready": "no", "why": why} if why else {"ready": "yes"}

    def choose(self, request: m.SelectRequest) -> Choice | tuple[int, str]:
        """A `Choice`, or (object id, rationale), for a request with at least one candidate."""
        raise NotImplementedError

    def select(self, request: m.SelectRequest) -> m.SelectReply:
        """Choose the next object to remove."""
        if not request.candidates:
            raise InvalidRequest("no candidates to choose from", step=request.step)
        answer = self.choose(request)
        choice = answer if isinstance(answer, Choice) else Choice(*answer)
        valid = sorted(c.object_id for c in request.candidates)
        if choice.object_id not in valid:
            raise TorcError(
                f"policy {self.policy!r} chose object {choice.object_id}, not a candidate",
                candidates=valid,
            )
        return m.SelectReply(
            object_id=choice.object_id,
            policy=self.policy,
            rationale=choice.rationale,
            graph=list(choice.graph),
            path=list(choice.path),
            vlm=choice.vlm,
            fallback=choice.fallback,
        )
