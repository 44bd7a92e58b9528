"""``python -m services.planner``: the executive (task planning) service."""

import argparse
import sys

from services.common.runtime import service_main
from services.planner.config import ExecutiveConfig
from services.planner.service import PlannerService


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="random", help="policy active at start")
    parser.add_argument("--no-snapshots", action="store_true", help="no images in step events")


def build(args: argparse.Namespace) -> PlannerService:
    config = ExecutiveConfig(
        ns=args.ns, default_policy=args.policy, snapshots=not args.no_snapshots
    )
    return PlannerService(config, args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc executive: runs episodes over the other services", build, add_args))
