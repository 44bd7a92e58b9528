"""Bookkeeping of one episode: its state, how a step can end it, failure texts."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from protocol import keys as K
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


# A restart of these mid-episode loses the episode's state (see `Epochs`).
STATEFUL_SERVICES = frozenset({K.SIM, K.PERCEPTION})


@dataclass
class Epochs:
    """The epoch of each service the episode has heard from, and which must not change.

    The sim holds the episode's world: which objects are in the bin, where the others
    lie, the arm's pose. A restarted sim loads a fresh scene, so replies from it describe
    a world that is not this episode's (removed objects back on the table). Perception
    fuses the episode's observations into one occlusion volume keyed by episode id; a
    restarted perception has forgotten the earlier views. A new epoch of either ends the
    episode with `service_error` (the bench reruns it), never a success.

    Grasp, motion and the policies answer each request from the request alone (scene,
    start state, candidates travel in it; the ORACLE re-reads the sim's scene when its
    cache is cold), so a restarted one answers as the old one would: its new epoch is
    recorded and the episode goes on.

    Attributes:
        seen: service name (``sim``, ``policy/random``) -> the epoch heard last.
        stateful: services whose epoch must stay fixed for the whole episode.
    """

    seen: dict[str, str] = field(default_factory=dict)
    stateful: frozenset[str] = STATEFUL_SERVICES

    def check(self, service: str, epoch: str) -> None:
        """Record `epoch` of `service` ("": it sent none, nothing to check).

        Raises:
            EpisodeOver: ``service_error``; a stateful service answered from a new epoch.
        """
        if not epoch:
            return
        before = self.seen.setdefault(service, epoch)
        if before == epoch:
            return
        if service in self.stateful:
            raise EpisodeOver(
                "service_error",
                f"{service} restarted during the episode (epoch {before} -> {epoch}); "
                "its state of this episode is lost",
            )
        self.seen[service] = epoch


@dataclass
class EpisodeState:
    request: m.EpisodeRequest
    info: m.EpisodeInfo
    picks: int = 0
    dropped: set[int] = field(default_factory=set)
    removed: set[int] = field(default_factory=set)  # in the bin
    steps: list[m.StepRecord] = field(default_factory=list)
    epochs: Epochs = field(default_factory=Epochs)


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
