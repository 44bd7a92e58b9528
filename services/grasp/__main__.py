"""``python -m services.grasp``: the grasp planning service."""

import argparse
import sys

from services.common.runtime import service_main
from services.grasp.service import GraspService


def build(args: argparse.Namespace) -> GraspService:
    return GraspService(instance=args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc grasp planning service", build))
