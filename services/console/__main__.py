"""``python -m services.console``: the web console of one cell."""

import argparse
import sys
from pathlib import Path

from services.common.runtime import service_main
from services.console.service import (
    DEFAULT_BIND,
    DEFAULT_PORT,
    SCENE_DIR,
    ConsoleConfig,
    ConsoleService,
)


def add_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"web page port (default {DEFAULT_PORT})"
    )
    parser.add_argument(
        "--bind",
        default=DEFAULT_BIND,
        help=f"address to listen on (default {DEFAULT_BIND}); any other address makes the "
        "console print a token that every request must carry",
    )
    parser.add_argument(
        "--scene-dir",
        type=Path,
        default=SCENE_DIR,
        help=f"scenes offered for a new episode (default {SCENE_DIR})",
    )


def build(args: argparse.Namespace) -> ConsoleService:
    config = ConsoleConfig(ns=args.ns, port=args.port, bind=args.bind, scene_dir=args.scene_dir)
    return ConsoleService(config, args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc web console: follow and drive one cell", build, add_args))
