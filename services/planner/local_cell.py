"""Every service of one cell in this process, called through the codec but not the bus.

For debugging and profiling the executive's loop step by step (one process, one
debugger). Each call still encodes the request and decodes it as the service would,
so wire validation is exercised; only Zenoh is skipped. The demo, the benchmarks and the
integration tests run each service as its own process instead.
"""

from __future__ import annotations

from typing import Any

from protocol import codec
from protocol import keys as K
from protocol.errors import ServiceUnavailable, TorcError
from services.common.service import Service
from services.grasp.service import GraspService
from services.motion.service import MotionService
from services.perception.service import PerceptionService
from services.planner.config import ExecutiveConfig
from services.planner.executive import Executive
from services.planner.policies.random import RandomPolicy
from services.sim.service import SimConfig, SimService


class LocalCell:
    """Routes `call(key, ...)` to in-process service handlers.

    Args:
        ns: the cell's namespace.
        services: the services to host; default sim, perception, grasp, motion, random.
        compress: encode requests and replies as a bus made with ``compress=True`` and its
            servers do (large arrays Zstandard-compressed).
    """

    def __init__(
        self, ns: str = "local", services: list[Service] | None = None, compress: bool = False
    ) -> None:
        self.keys = K.Keys(ns)
        self.compress_min = codec.COMPRESS_MIN_BYTES if compress else None
        self.services = services or [
            SimService(SimConfig()),
            PerceptionService(),
            GraspService(),
            MotionService(),
            RandomPolicy(),
        ]
        self._routes: dict[str, tuple[type, Any, Service]] = {}
        for service in self.services:
            for ep in service.endpoints():
                route = (ep.request, ep.handler, service)
                self._routes[self.keys.endpoint(service.name, ep.name)] = route
        self.published: list[Any] = []

    def call(self, key: str, request: Any, reply_type: type, timeout_s: float) -> Any:
        """Encode, decode, handle, encode, decode: a bus call without the transport."""
        return self.call_with_epoch(key, request, reply_type, timeout_s)[0]

    def call_with_epoch(
        self, key: str, request: Any, reply_type: type, timeout_s: float
    ) -> tuple[Any, str]:
        """`call`, with the serving service's epoch (fixed: these services never restart).

        A raised `TorcError` carries the epoch in ``evidence["epoch"]``, as over the bus.
        """
        if key not in self._routes:
            raise ServiceUnavailable(f"nothing serves {key} in this local cell", key=key)
        request_type, handler, service = self._routes[key]
        try:
            reply = handler(codec.decode(codec.encode(request, self.compress_min), request_type))
        except TorcError as exc:
            exc.evidence.setdefault("epoch", service.epoch)
            raise
        return codec.decode(codec.encode(reply, self.compress_min), reply_type), service.epoch

    def publish(self, key: str, msg: Any) -> None:
        """Keep published messages (step events) for inspection."""
        self.published.append(msg)

    def executive(self, config: ExecutiveConfig | None = None) -> Executive:
        """An executive that talks to this cell."""
        return Executive(config or ExecutiveConfig(ns=self.keys.ns), self)
