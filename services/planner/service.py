"""The executive as a service: run episodes, switch the active policy, stream step events."""

from __future__ import annotations

from typing import Any, Protocol

from protocol import keys as K
from protocol import messages as m
from protocol.errors import NotFound, ServiceUnavailable
from services.common.service import Endpoint, Service
from services.planner.config import ExecutiveConfig
from services.planner.executive import Executive

LIVELINESS_TIMEOUT_S = 1.0  # wait for the router's liveliness answer [s]


class Liveliness(Protocol):
    """What the planner needs to see which services run (the bus has it)."""

    def alive(self, key_expr: str, timeout_s: float = ...) -> list[str]: ...


class PlannerService(Service):
    """Serves `run_episode` (long) and `set_policy` (quick, answered while an episode runs).

    Both refuse a policy whose service holds no liveliness token in this cell, so that a
    misspelt or stopped policy is an error at once, not a failed step later.
    """

    name = K.PLANNER
    workers = 2

    def __init__(self, config: ExecutiveConfig, instance: str = "0") -> None:
        super().__init__(instance)
        self.config = config
        self.executive: Executive | None = None
        self._liveliness: Liveliness | None = None

    def on_connect(self, client: Any) -> None:
        self.executive = Executive(self.config, client)
        self._liveliness = client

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

    def live_policies(self) -> list[str]:
        """Names of the selection policies with a live service in this cell, sorted."""
        if self._liveliness is None:
            raise ServiceUnavailable("the executive is not connected to the bus yet")
        keys = self._exec().keys
        services = (
            keys.parse_alive(key)[0]
            for key in self._liveliness.alive(keys.alive_all(), LIVELINESS_TIMEOUT_S)
        )
        return sorted({s.removeprefix("policy/") for s in services if s.startswith("policy/")})

    def check_live(self, policy: str) -> None:
        """Raise `NotFound` naming the live policies unless `policy` has a live service."""
        K.check_name(policy, "policy name")
        live = self.live_policies()
        if policy not in live:
            raise NotFound(
                f"policy {policy!r} has no live service in cell {self.config.ns!r}; "
                f"running: {', '.join(live) or 'none'}; the active policy stays "
                f"{self._exec().policy!r}",
                policy=policy,
            )

    def run_episode(self, request: m.EpisodeRequest) -> m.EpisodeResult:
        """Run one episode to its end (with `request.policy`, refused when it is not live)."""
        if request.policy:
            self.check_live(request.policy)
        return self._exec().run(request)

    def set_policy(self, request: m.SetPolicyRequest) -> m.SetPolicyReply:
        """Switch the active policy; the running episode uses it from its next step.

        Raises:
            NotFound: no service of that policy is live; the active policy stays.
        """
        self.check_live(request.policy)
        previous = self._exec().set_policy(request.policy)
        return m.SetPolicyReply(policy=request.policy, previous=previous)
