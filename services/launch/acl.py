"""Who may do what on a secured router: the access-control section of its Zenoh config.

Every service process logs in with its own role (its service name, ``policy/random`` as
``policy-random``); the commands log in as `OPERATOR` (``torc status``, ``episode``,
``policy``), `BENCH` or `REPLAY`; a display that only watches logs in as `VIEWER`; the
benchmark cells a host announces (``torc cell``) as `K.CELL`.
Everything not allowed here is denied (``default_permission: deny``):

- A service alone declares queryables, replies, publishes and holds liveliness tokens on
  its own keys (``torc/<ns>/<service>/**``, ``torc/<ns>/alive/<service>/**``), and the router
  hands it the queries on them; a queryable anyone else declares there is refused, so it
  never receives that service's requests (service identity).
- Calls (queries, and their replies back) follow `CALLS`: only the planner calls
  sim/execute and sim/reset, only the ORACLE policy and the bench read sim/state and
  sim/scene, the VLM policies call the gateway, perception calls the segmenter and the gateway.
- Subscriptions follow `SUBSCRIBES`; the viewer may only subscribe to the step events.
- Publications on another service's keys follow `PUBLISHES`: only `torc replay` may put
  recorded step events on the planner's events topic (for the consoles to show).
- Every role may list liveliness tokens (``torc status``, readiness).

Rules match key expressions under any namespace (``torc/*/...``). Schema: Zenoh 1.x
``access_control`` (``rules``/``subjects``/``policies``, DEFAULT_CONFIG.json5).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from protocol import keys as K
from protocol.secure import BENCH, OPERATOR, REPLAY, VIEWER, role_of

_HEALTH = ("*/health", "policy/*/health")  # every service's health endpoint
_CONTROL = (  # what the commands drive: the planner, the policies (replay, HUMAN answers)
    f"{K.PLANNER}/**",
    "policy/*/**",
    *_HEALTH,
)
_PRIVILEGED = (f"{K.SIM}/{K.SIM_STATE}", f"{K.SIM}/{K.SIM_SCENE}")

# role -> key expressions under torc/<ns>/ it may query (and get replies on).
CALLS: dict[str, tuple[str, ...]] = {
    K.PLANNER: (
        *(f"{K.SIM}/{e}" for e in (K.SIM_OBSERVE, K.SIM_EXECUTE, K.SIM_RESET, K.SIM_EPISODE)),
        f"{K.PERCEPTION}/**",
        f"{K.GRASP}/**",
        f"{K.MOTION}/**",
        "policy/*/**",
        *_HEALTH,
    ),
    K.PERCEPTION: (f"{K.SEGMENTER}/{K.SEGMENT}", f"{K.VLM}/{K.VLM_GENERATE}"),  # remote, vlm
    role_of(K.policy_service("oracle")): _PRIVILEGED,
    role_of(K.policy_service("vlm_select")): (f"{K.VLM}/**",),
    role_of(K.policy_service("vlm_grasps")): (f"{K.VLM}/**",),
    role_of(K.policy_service("vlm_fixes_dg")): (f"{K.VLM}/**",),
    K.CONSOLE: _CONTROL,
    OPERATOR: _CONTROL,
    REPLAY: _CONTROL,
    BENCH: (*_CONTROL, *_PRIVILEGED),
}

# role -> key expressions under torc/<ns>/ it may subscribe to.
SUBSCRIBES: dict[str, tuple[str, ...]] = {
    K.CONSOLE: (f"{K.PLANNER}/{K.PLANNER_EVENTS}", "policy/human/prompt"),
    OPERATOR: (f"{K.PLANNER}/**", "policy/*/**"),
    BENCH: (f"{K.PLANNER}/**",),
    VIEWER: (f"{K.PLANNER}/{K.PLANNER_EVENTS}",),
}

# role -> key expressions under torc/<ns>/ of other services it may publish on.
PUBLISHES: dict[str, tuple[str, ...]] = {
    REPLAY: (f"{K.PLANNER}/{K.PLANNER_EVENTS}",),
}

CLIENT_ROLES = (OPERATOR, BENCH, REPLAY, VIEWER)


def roles(services: Iterable[str]) -> list[str]:
    """Every role of a cell running `services` (service names): one per service, the bench
    cell's announcement (`torc cell`), then the clients."""
    return list(dict.fromkeys([*(role_of(s) for s in services), K.CELL, *CLIENT_ROLES]))


def _under(exprs: Iterable[str]) -> list[str]:
    return [f"{K.ROOT}/*/{e}" for e in exprs]


def _rule(rule_id: str, flow: str, messages: list[str], exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": exprs,
    }


def _role_rules(role: str, service: str | None) -> list[dict[str, Any]]:
    """The allow rules of one role (`service`: the service it runs, None for a client role)."""
    rules = []
    if service is not None:
        own = _under([f"{service}/**", f"alive/{service}/**"])
        rules += [
            _rule(
                f"{role}/own-in", "ingress",
                ["declare_queryable", "reply", "put", "delete", "declare_subscriber",
                 "liveliness_token"],
                own,
            ),
            _rule(f"{role}/own-out", "egress", ["query", "put", "delete"], own),
        ]  # fmt: skip
    calls = _under(CALLS.get(role, ()))
    if calls:
        rules += [
            _rule(f"{role}/call-in", "ingress", ["query"], calls),
            _rule(f"{role}/call-out", "egress", ["reply"], calls),
        ]
    puts = _under(PUBLISHES.get(role, ()))
    if puts:
        rules.append(_rule(f"{role}/pub-in", "ingress", ["put"], puts))
    subs = _under(SUBSCRIBES.get(role, ()))
    if subs:
        rules += [
            _rule(f"{role}/sub-in", "ingress", ["declare_subscriber"], subs),
            _rule(f"{role}/sub-out", "egress", ["put", "delete"], subs),
        ]
    return rules


def _common_rules() -> list[dict[str, Any]]:
    """What every role may do: watch liveliness, learn which routes exist."""
    alive = [f"{K.ROOT}/*/alive/**"]
    return [
        _rule(
            "all/alive-in", "ingress", ["liveliness_query", "declare_liveliness_subscriber"], alive
        ),
        _rule("all/alive-out", "egress", ["liveliness_token"], alive),
        # declarations the router forwards, so a client knows a route exists; what flows
        # over a route is checked by the rules above
        _rule(
            "all/routes-out",
            "egress",
            ["declare_subscriber", "declare_queryable"],
            [f"{K.ROOT}/**"],
        ),
    ]


def access_control(
    services: Iterable[str], hosts_of: dict[str, list[str]] | None = None
) -> dict[str, Any]:
    """The router's ``access_control`` config section for a cell running `services`.

    Args:
        services: the services' names.
        hosts_of: role -> the hosts whose certificate it may log in with (their certificates'
            common names); a role's rules then hold only over those hosts' links. None: any
            certificate of the cell's CA.
    """
    services = list(dict.fromkeys(services))
    by_role = {role_of(s): s for s in [*services, K.CELL]}
    all_roles = roles(services)
    rules = _common_rules()
    subjects: list[dict[str, Any]] = [{"id": "all", "usernames": all_roles}]
    policies: list[dict[str, Any]] = [
        {"id": "all", "rules": [r["id"] for r in rules], "subjects": ["all"]}
    ]
    for role in all_roles:
        own = _role_rules(role, by_role.get(role))
        if not own:
            continue
        rules += own
        subject: dict[str, Any] = {"id": role, "usernames": [role]}
        if hosts_of is not None:
            subject["cert_common_names"] = hosts_of[role]
        subjects.append(subject)
        policies.append({"id": role, "rules": [r["id"] for r in own], "subjects": [role]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
