"""``python -m services.perception``: the perception service."""

import argparse
import sys

from services.common.runtime import service_main
from services.perception.backends import add_segmentation_arg
from services.perception.boundaries import BoundaryConfig
from services.perception.occlusion import VolumeConfig
from services.perception.pointcloud import CloudConfig
from services.perception.segmentation import Segmenter
from services.perception.service import PerceptionService


def _triple(text: str) -> tuple[float, float, float]:
    """'x,y,z' [m] -> a 3-tuple (argparse turns the ValueError into a one-line error)."""
    values = tuple(float(v) for v in text.split(","))
    if len(values) != 3:
        raise ValueError(f"expected x,y,z, got {text!r}")
    return values


def add_args(parser: argparse.ArgumentParser) -> None:
    v = VolumeConfig()
    parser.add_argument(
        "--voxel-m", type=float, default=CloudConfig.voxel_m,
        help=f"point-cloud downsampling voxel [m] (default {CloudConfig.voxel_m})",
    )  # fmt: skip
    parser.add_argument(
        "--volume-voxel-m", type=float, default=v.voxel_m,
        help=f"occlusion-volume voxel edge [m] (default {v.voxel_m})",
    )  # fmt: skip
    parser.add_argument(
        "--volume-lower-m", type=_triple, default=v.lower_m, metavar="X,Y,Z",
        help=f"occlusion-volume lower corner, world frame [m] (default {v.lower_m})",
    )  # fmt: skip
    parser.add_argument(
        "--volume-upper-m", type=_triple, default=v.upper_m, metavar="X,Y,Z",
        help=f"occlusion-volume upper corner, world frame [m] (default {v.upper_m})",
    )  # fmt: skip
    parser.add_argument(
        "--dilation-px", type=int, default=BoundaryConfig.dilation_px,
        help=f"mask dilation for object adjacency [px] (default {BoundaryConfig.dilation_px})",
    )  # fmt: skip
    add_segmentation_arg(parser)


def build(args: argparse.Namespace) -> PerceptionService:
    return PerceptionService(
        CloudConfig(voxel_m=args.voxel_m),
        args.instance,
        volume=VolumeConfig(
            lower_m=args.volume_lower_m, upper_m=args.volume_upper_m, voxel_m=args.volume_voxel_m
        ),
        boundary=BoundaryConfig(dilation_px=args.dilation_px),
        segmenter=Segmenter(args.segmentation, target_by=args.grounding),
        ns=args.ns,
    )


if __name__ == "__main__":
    sys.exit(service_main("torc perception service", build, add_args))
