"""``python -m services.sim``: the MuJoCo simulator service."""

import argparse
import sys
from pathlib import Path

from services.common.runtime import service_main
from services.sim.service import SCENE_DIR, SimConfig, SimService
from services.sim.variation import add_variation_args, variation_configs


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="demo", help="scene name or .json path (default demo)")
    parser.add_argument("--scene-dir", type=Path, default=SCENE_DIR, help="where names resolve")
    parser.add_argument(
        "--no-sleep",
        dest="sleep",
        action="store_false",
        help="simulate every body at every step (default: bodies at rest sleep)",
    )
    add_variation_args(parser, perturb_mm=0.0, perturb_deg=0.0)


def build(args: argparse.Namespace) -> SimService:
    perturb, depth_noise = variation_configs(args)
    config = SimConfig(
        scene=args.scene,
        scene_dir=args.scene_dir,
        sleep=args.sleep,
        perturb=perturb,
        depth_noise=depth_noise,
    )
    return SimService(config, args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc MuJoCo simulator service", build, add_args))
