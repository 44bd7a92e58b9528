"""`torc policy list` and `torc policy use NAME`: the selection policies of a running cell."""

from __future__ import annotations

import argparse
import sys
from collections import Counter

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import TorcError
from services.launch import flags
from services.launch.episode import BAD_INPUT
from services.launch.secure import add_secure_arg
from services.launch.status import live_services
from services.launch.up import DEFAULT_CONNECT, DEFAULT_NS

PLANNER_TIMEOUT_S = 5.0  # wait for the planner's health or set_policy reply [s]

EPILOG = """\
examples:
  torc policy list                  live policy services; * marks the planner's active one
  torc policy use dg_select         the running episode uses it from its next step
"""


def add_policy_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc policy`: a `list` or `use NAME` action and where the cell is."""
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    listing = actions.add_parser(
        "list", help="live policy services and the planner's active one",
        description="live policy services (from their liveliness tokens) and the active one",
    )  # fmt: skip
    use = actions.add_parser(
        "use", help="make NAME the planner's active policy (from the next step on)",
        description="make NAME the planner's active policy; the running episode uses it "
        "from its next step. A policy with no live service is refused.",
    )  # fmt: skip
    use.add_argument("policy", metavar="NAME", type=flags.name, help="policy name, e.g. random")
    for sub in (listing, use):
        sub.add_argument(
            "--connect", type=flags.endpoint, default=DEFAULT_CONNECT,
            help=f"router of the cell (default {DEFAULT_CONNECT})",
        )  # fmt: skip
        sub.add_argument(
            "--ns", type=flags.name, default=DEFAULT_NS,
            help=f"cell namespace (default {DEFAULT_NS})",
        )  # fmt: skip
        add_secure_arg(sub)


def cmd_policy(args: argparse.Namespace) -> int:
    """Run `torc policy list` or `torc policy use NAME`.

    Returns:
        0 on success; 1 when the cell cannot be reached; 2 when the planner refused the
        policy (unknown or not running), which leaves the active one as it was.
    """
    try:
        with flags.connect(args.connect, "policy", args.secure) as bus:
            if args.action == "list":
                print(format_policies(live_policies(bus, args.ns), active_policy(bus, args.ns)))
                return 0
            reply = bus.call(
                K.Keys(args.ns).endpoint(K.PLANNER, K.PLANNER_SET_POLICY),
                m.SetPolicyRequest(policy=args.policy),
                m.SetPolicyReply,
                PLANNER_TIMEOUT_S,
            )
    except BAD_INPUT as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"[policy] active policy {reply.policy} (was {reply.previous}); from the next step on")
    return 0


def live_policies(bus: Bus, ns: str) -> dict[str, int]:
    """Live instances per selection policy of cell `ns`, from the liveliness tokens."""
    services = Counter(service for _, service, _ in live_services(bus, ns))
    return {
        name.removeprefix("policy/"): n
        for name, n in sorted(services.items())
        if name.startswith("policy/")
    }


def active_policy(bus: Bus, ns: str) -> str | None:
    """The planner's active policy (from its health reply); None when no planner answers."""
    try:
        health = bus.call(
            K.Keys(ns).endpoint(K.PLANNER, K.HEALTH),
            m.HealthRequest(),
            m.HealthReply,
            PLANNER_TIMEOUT_S,
        )
    except TorcError:
        return None  # said in the listing: "no planner answers"
    return health.detail.get("policy")


def format_policies(live: dict[str, int], active: str | None) -> str:
    """A table of live policies with their instance count; ``*`` marks the active one."""
    lines = ["  POLICY            INSTANCES"]
    lines += [f"{'*' if n == active else ' '} {n:<17} {k}" for n, k in live.items()]
    if not live:
        lines.append("  (no live policy service)")
    if active is None:
        lines.append("active: unknown (no planner answers in this cell)")
    elif active not in live:
        lines.append(f"active: {active} (no live service: its steps will fail)")
    else:
        lines.append(f"active: {active}")
    return "\n".join(lines)
