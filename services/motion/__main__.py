"""``python -m services.motion``: the motion planning service."""

import argparse
import sys

from services.common.runtime import service_main
from services.motion.service import MotionService


def build(args: argparse.Namespace) -> MotionService:
    return MotionService(instance=args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc motion planning service (OMPL + Pink)", build))
