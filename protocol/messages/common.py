"""Messages every service shares: typed error replies and health checks."""

from __future__ import annotations

from typing import Any

from protocol.codec import message


@message("torc.ErrorReply")
class ErrorReply:
    """A failed request, as it crosses the wire.

    Attributes:
        code: error class code (see `protocol.errors.ERROR_CLASSES`).
        message: human-readable text saying what failed and what would have worked.
        evidence: machine-readable details (values are msgpack-native types).
        service: the service that raised it.
    """

    code: str
    message: str
    evidence: dict[str, Any]
    service: str


@message("torc.HealthRequest")
class HealthRequest:
    """Ask a service whether it is up."""


@message("torc.HealthReply")
class HealthReply:
    """A service's answer to `HealthRequest`.

    Attributes:
        service: service name (`sim`, `grasp`, ...).
        instance: instance id (unique per process).
        version: torc version string of the running code.
        uptime_s: seconds since the service started [s].
        detail: service-specific status (backend name, scene loaded, ...).
    """

    service: str
    instance: str
    version: str
    uptime_s: float
    detail: dict[str, str]
