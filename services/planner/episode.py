"""Bookkeeping of one episode: its state, how a step can end it, failure texts."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from protocol import messages as m
from protocol.errors import PlanningFailed, RequestTimeout, ServiceUnavailable
from protocol.messages.planner import EndReason


class StepFailed(Exception):
    """A step that cannot go on; raised `from` the error that stopped it, if any."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail

    @property
    def reason(self) -> EndReason:
        """ "service_error" when a service was unreachable or silent, else "step_failed"."""
        return failure_reason(self.__cause__)


def failure_reason(cause: BaseException | None) -> EndReason:
    """The end reason of a failure caused by `cause`: infrastructure or a failed step."""
    if isinstance(cause, (ServiceUnavailable, RequestTimeout)):
        return "service_error"
    return "step_failed"


def why(exc: PlanningFailed, limit: int = 3) -> str:
    """The planner's message plus the first per-grasp failures from its evidence."""
    failures = exc.evidence.get("failures") or []
    if not failures:
        return exc.message
    shown = "; ".join(str(f)[:160] for f in failures[:limit])
    more = f" (+{len(failures) - limit} more)" if len(failures) > limit else ""
    return f"{exc.message}: {shown}{more}"


def with_times(record: m.StepRecord, times: dict[str, float], step_s: float) -> m.StepRecord:
    return dataclasses.replace(record, service_s=dict(times), step_s=step_s)


@dataclass
class EpisodeState:
    request: m.EpisodeRequest
    info: m.EpisodeInfo
    picks: int = 0
    dropped: set[int] = field(default_factory=set)
    removed: set[int] = field(default_factory=set)  # in the bin
    steps: list[m.StepRecord] = field(default_factory=list)


class EpisodeOver(Exception):
    """The episode ends here (not an error of the executive)."""

    def __init__(
        self,
        reason: EndReason,
        detail: str,
        record: m.StepRecord | None = None,
        snapshot: bytes = b"",
    ) -> None:
        super().__init__(detail)
        self.reason, self.detail, self.record, self.snapshot = reason, detail, record, snapshot
