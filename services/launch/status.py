"""What runs on a router: live services from liveliness tokens, and their health replies."""

from __future__ import annotations

from dataclasses import dataclass, field

import zenoh

from protocol import codec
from protocol.bus import RELIABLE, Bus
from protocol.errors import ConfigError, DecodeError
from protocol.keys import HEALTH, PLANNER, ROOT, Keys, alive_all_namespaces
from protocol.messages import ErrorReply, HealthReply, HealthRequest

HEALTH_TIMEOUT_S = 1.0  # default wait for health replies [s]


def live_services(bus: Bus, ns: str | None = None) -> list[tuple[str, str, str]]:
    """(ns, service, instance) of every liveliness token, sorted.

    Args:
        bus: an open bus on the router to ask.
        ns: only this namespace; None: every namespace on the router.
    """
    expr = Keys(ns).alive_all() if ns is not None else alive_all_namespaces()
    found = []
    for key in bus.alive(expr):
        parts = key.split("/")
        if len(parts) < 5 or parts[0] != ROOT:
            continue  # not a torc token (cannot match the wildcard, but be safe)
        try:
            service, instance = Keys(parts[1]).parse_alive(key)
        except ConfigError:
            continue  # a namespace torc would not name; not one of ours
        found.append((parts[1], service, instance))
    return sorted(found)


@dataclass(frozen=True)
class ServiceStatus:
    """One live service instance and what its health endpoint said.

    Attributes:
        ns: namespace (cell).
        service: service name.
        instance: instance id.
        uptime_s: uptime from the health reply [s]; None when it did not answer.
        version: version from the health reply; None when it did not answer.
        error: why there is no health reply; None when there is one.
        detail: service-specific status from the health reply (the planner's ``policy``).
    """

    ns: str
    service: str
    instance: str
    uptime_s: float | None = None
    version: str | None = None
    error: str | None = None
    detail: dict[str, str] = field(default_factory=dict)


def service_status(
    bus: Bus, ns: str | None = None, timeout_s: float = HEALTH_TIMEOUT_S
) -> list[ServiceStatus]:
    """Live services with their health: one query per service, answered by all its instances.

    Args:
        bus: an open bus on the router to ask.
        ns: only this namespace; None: every namespace.
        timeout_s: how long to wait for health replies [s].
    """
    live = live_services(bus, ns)
    groups = sorted({(n, s) for n, s, _ in live})
    pending = {
        group: _ask_health(bus, Keys(group[0]).endpoint(group[1], HEALTH), timeout_s)
        for group in groups
    }  # all queries in flight at once
    answers: dict[tuple[str, str], dict[str, HealthReply | str]] = {
        group: _collect(replies) for group, replies in pending.items()
    }
    rows = []
    for n, service, instance in live:
        answer = answers[(n, service)].get(instance)
        silent = f"no health reply within {timeout_s:.1f} s"
        if answer is None:
            answer = answers[(n, service)].get("", silent)
        if answer == ZENOH_TIMEOUT:  # Zenoh's own words for the same condition
            answer = silent
        if isinstance(answer, HealthReply):
            rows.append(
                ServiceStatus(
                    n, service, instance, answer.uptime_s, answer.version, detail=answer.detail
                )
            )
        else:
            rows.append(ServiceStatus(n, service, instance, error=answer))
    return rows


def _ask_health(bus: Bus, key: str, timeout_s: float):
    """Start a health query that every instance serving `key` answers (no consolidation)."""
    return bus.session.get(
        key,
        payload=codec.encode(HealthRequest()),
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=timeout_s,
        **RELIABLE,
    )


ZENOH_TIMEOUT = "Timeout"  # the error text of a Zenoh query that got no reply in time


def _collect(replies) -> dict[str, HealthReply | str]:
    """Health replies by instance; an error not tied to an instance goes under ''."""
    out: dict[str, HealthReply | str] = {}
    for reply in replies:
        if reply.ok is not None:
            try:
                health = codec.decode(reply.ok.payload.to_bytes(), HealthReply)
            except DecodeError as exc:
                out.setdefault("", f"bad health reply: {exc}")
                continue
            out[health.instance] = health
            continue
        raw = reply.err.payload.to_bytes()
        try:
            err = codec.decode(raw, ErrorReply)
            text = f"{err.code}: {err.message}"
        except DecodeError:
            text = raw.decode("utf-8", "replace")  # Zenoh's own errors are plain text
        out.setdefault("", text)
    return out


def format_status(rows: list[ServiceStatus] | list[tuple[str, str, str]]) -> str:
    """A text table of services: NS, SERVICE, INSTANCE and, for `ServiceStatus` rows, health.

    The planner's row also names its active selection policy.
    """
    if not rows:
        return "no live services"
    table = [("NS", "SERVICE", "INSTANCE", "UPTIME", "VERSION / ERROR")]
    for row in rows:
        if isinstance(row, ServiceStatus):
            uptime = _format_uptime(row.uptime_s) if row.uptime_s is not None else "-"
            health = row.version if row.error is None else f"error: {row.error}"
            if row.service == PLANNER and "policy" in row.detail:
                health = f"{health or ''}, active policy {row.detail['policy']}"
            table.append((row.ns, row.service, row.instance, uptime, health or ""))
        else:
            table.append((*row, "", ""))
    widths = [max(len(r[i]) for r in table) for i in range(4)]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(r[:4], widths, strict=True)) + "  " + r[4]
        for r in table
    ]
    return "\n".join(line.rstrip() for line in lines)


def _format_uptime(seconds: float) -> str:
    """``42.0 s``, ``12 min 5 s`` or ``3 h 2 min``."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(int(seconds), 60)
    if minutes < 60:
        return f"{minutes} min {secs} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes} min"
