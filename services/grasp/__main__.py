"""``python -m services.grasp``: the grasp planning service."""

import argparse
import sys

from protocol.errors import ConfigError
from services.common.runtime import service_main
from services.grasp.service import GraspService


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--processes",
        type=int,
        default=1,
        help="plan a scene's objects across this many worker processes (default 1: in this "
        "process); the answers are the same; it is faster where cores are free and a scene "
        "has many objects of similar cost, and each worker holds its own robot model",
    )


def build(args: argparse.Namespace) -> GraspService:
    if args.processes < 1:
        raise ConfigError("--processes must be >= 1", got=args.processes)
    return GraspService(instance=args.instance, processes=args.processes)


if __name__ == "__main__":
    sys.exit(service_main("torc grasp planning service", build, add_args))
