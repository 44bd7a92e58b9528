"""The executive as a service: run episodes, switch the active policy, stream step events."""

from __future__ import annotations

from typing import Any

from protocol import keys as K
from protocol import messages as m
from protocol.errors import ServiceUnavailable
from services.common.service import Endpoint, Service
from services.planner.config import ExecutiveConfig
from services.planner.executive import Executive


class PlannerService(Service):
    """Serves `run_episode` (long) and `set_policy` (quick, answered while an episode runs)."""

    name = K.PLANNER
    workers = 2

    def __init__(self, config: ExecutiveConfig, instance: str = "0") -> None:
        super().__init__(instance)
        self.config = config
        self.executive: Executive | None = None

    def on_connect(self, client: Any) -> None:
        self.executive = Executive(self.config, client)

    def endpoints(self) -> list[Endpoint]:
        return [
            Endpoint(K.PLANNER_RUN, m.EpisodeRequest, self.run_episode),
            Endpoint(K.PLANNER_SET_POLICY, m.SetPolicyRequest, self.set_policy),
        ]

    def health_detail(self) -> dict[str, str]:
        return {"policy": self.executive.policy if self.executive else self.config.default_policy}

    def _exec(self) -> Executive:
        if self.executive is None:
            raise ServiceUnavailable("the executive is not connected to the bus yet")
        return self.executive

    def run_episode(self, request: m.EpisodeRequest) -> m.EpisodeResult:
        """Run one episode to its end."""
        return self._exec().run(request)

    def set_policy(self, request: m.SetPolicyRequest) -> m.SetPolicyReply:
        """Switch the active policy; the running episode uses it from its next step."""
        previous = self._exec().set_policy(request.policy)
        return m.SetPolicyReply(policy=request.policy, previous=previous)
