"""``python -m services.perception``: the perception service."""

import argparse
import sys

from services.common.runtime import service_main
from services.perception.pointcloud import CloudConfig
from services.perception.service import PerceptionService


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--voxel-m", type=float, default=CloudConfig.voxel_m, help="voxel [m]")


def build(args: argparse.Namespace) -> PerceptionService:
    return PerceptionService(CloudConfig(voxel_m=args.voxel_m), args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc perception service", build, add_args))
