"""``python -m services.sim``: the MuJoCo simulator service."""

import argparse
import sys
from pathlib import Path

from services.common.runtime import service_main
from services.sim.service import SCENE_DIR, SimConfig, SimService


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="demo", help="scene name or .json path (default demo)")
    parser.add_argument("--scene-dir", type=Path, default=SCENE_DIR, help="where names resolve")


def build(args: argparse.Namespace) -> SimService:
    return SimService(SimConfig(scene=args.scene, scene_dir=args.scene_dir), args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc MuJoCo simulator service", build, add_args))
