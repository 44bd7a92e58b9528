"""The base class of a torc service: a plain object with typed handlers, no Zenoh inside."""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

from protocol.messages import HealthReply, HealthRequest

VERSION = "0.1.0"


@dataclass(frozen=True)
class Endpoint:
    """One request handler of a service.

    Attributes:
        name: endpoint segment of the key (``torc/<ns>/<service>/<name>``).
        request: the request message type the handler takes.
        handler: typed request in, typed reply out; raises a `TorcError` on failure.
    """

    name: str
    request: type
    handler: Callable[[Any], Any]


class Service:
    """Base of every service. Subclasses set `name` and list their `endpoints()`.

    Attributes:
        epoch: 16 random hex digits chosen when this instance starts; the runtime's bus
            sends it with every reply (see `protocol.bus`) and `health` reports it, so a
            caller can tell a restarted service from the one it talked to before.
    """

    name: ClassVar[str] = ""
    workers: ClassVar[int] = 1  # handler threads; >1 lets quick requests pass a long one

    def __init__(self, instance: str = "0") -> None:
        self.instance = instance
        self._started = time.monotonic()
        self.epoch = secrets.token_hex(8)  # as protocol.bus.new_epoch, without Zenoh here

    def endpoints(self) -> list[Endpoint]:
        """The service's request handlers (the runtime adds `health`)."""
        return []

    def on_connect(self, client: Any) -> None:
        """Called once with the process's bus client, for services that call others."""

    def health_detail(self) -> dict[str, str]:
        """Service-specific status for the health reply."""
        return {}

    def health(self, _request: HealthRequest) -> HealthReply:
        """Answer a health request; the detail always names this instance's `epoch`."""
        return HealthReply(
            service=self.name,
            instance=self.instance,
            version=VERSION,
            uptime_s=time.monotonic() - self._started,
            detail={**self.health_detail(), "epoch": self.epoch},
        )

    def close(self) -> None:
        """Release resources (renderers, files) when the process stops."""
