"""The torc error hierarchy. Each error carries a wire code and its evidence.

A handler raises one of these; the bus runtime turns it into a typed `ErrorReply`
and the caller's client turns the reply back into the same class.
"""

from __future__ import annotations

from typing import Any, ClassVar


class TorcError(Exception):
    """Base of every torc error.

    Args:
        message: what went wrong and, where possible, what would have worked.
        **evidence: machine-readable details (object id, candidate counts, valid choices).
    """

    code: ClassVar[str] = "internal"

    def __init__(self, message: str, **evidence: Any) -> None:
        super().__init__(message)
        self.message = message
        self.evidence = evidence

    def __str__(self) -> str:
        if not self.evidence:
            return self.message
        details = ", ".join(f"{k}={v!r}" for k, v in self.evidence.items())
        return f"{self.message} ({details})"


class DecodeError(TorcError):
    """A message failed validation; `field` names the offending field."""

    code = "decode"

    def __init__(self, message: str, field: str = "", **evidence: Any) -> None:
        super().__init__(f"{field}: {message}" if field else message, field=field, **evidence)
        self.field = field


class InvalidRequest(TorcError):
    """A well-formed request asks for something impossible (unknown object, bad value)."""

    code = "invalid_request"


class TrajectoryRejected(InvalidRequest):
    """An executor refused a trajectory before moving: it breaks a joint limit (position,
    velocity, acceleration, jerk), is not finite, or does not start at the measured state.
    `rule` in the evidence names which."""

    code = "trajectory_rejected"


class NotFound(TorcError):
    """A named thing (object, policy, scene, service) does not exist."""

    code = "not_found"


class PlanningFailed(TorcError):
    """A planner (grasp, motion, task) found no solution within its limits."""

    code = "planning_failed"


class ExecutionFailed(TorcError):
    """The simulator or robot could not carry out a command."""

    code = "execution_failed"


class RequestTimeout(TorcError):
    """No reply arrived within the request's timeout."""

    code = "timeout"


class ServiceUnavailable(TorcError):
    """No live service answers the key (not started, crashed, or unreachable)."""

    code = "unavailable"


class ConfigError(TorcError):
    """A configuration value is missing or out of range."""

    code = "config"


class VlmNotConfigured(ServiceUnavailable):
    """The VLM gateway runs without a usable backend (none chosen, no API key, no model);
    `why` in the evidence says what to set."""

    code = "vlm_not_configured"


class VlmCacheMiss(NotFound):
    """The replay backend has no recorded answer for this request (`key` in the evidence)."""

    code = "vlm_cache_miss"


class VlmQuotaExhausted(TorcError):
    """The provider's daily quota is spent; retrying before it resets cannot succeed."""

    code = "vlm_quota_exhausted"


class VlmProviderError(TorcError):
    """The model provider refused or failed the call (after the retries it allows)."""

    code = "vlm_provider"


class VlmBadAnswer(TorcError):
    """The model answered, but not with JSON that satisfies the request's schema;
    `problem` says what was wrong and `text` holds (the start of) the answer."""

    code = "vlm_bad_answer"


ERROR_CLASSES: dict[str, type[TorcError]] = {
    cls.code: cls
    for cls in (
        TorcError,
        DecodeError,
        InvalidRequest,
        TrajectoryRejected,
        NotFound,
        PlanningFailed,
        ExecutionFailed,
        RequestTimeout,
        ServiceUnavailable,
        ConfigError,
        VlmNotConfigured,
        VlmCacheMiss,
        VlmQuotaExhausted,
        VlmProviderError,
        VlmBadAnswer,
    )
}
