"""The `torc` command: every user command is a sub-command here."""

from __future__ import annotations

import argparse
import os
import sys

from services.bench.dataset import add_dataset_args, cmd_dataset
from services.bench.runner import add_bench_args, cmd_bench
from services.launch.demo import add_demo_args, cmd_demo
from services.launch.up import (
    add_router_args,
    add_status_args,
    add_up_args,
    cmd_router,
    cmd_status,
    cmd_up,
)

COMMANDS = {
    "demo": (cmd_demo, add_demo_args, "run one episode on the bundled demo scene, headless"),
    "up": (cmd_up, add_up_args, "start a router and every service, until Ctrl-C"),
    "status": (cmd_status, add_status_args, "list live services and their health"),
    "router": (cmd_router, add_router_args, "run a Zenoh router only (robot PC)"),
    "bench": (
        cmd_bench,
        add_bench_args,
        "run selection policies on the scene dataset; JSONL per episode, HTML report",
    ),
    "dataset": (
        cmd_dataset,
        add_dataset_args,
        "generate cluttered scenes, prune them and keep those the ORACLE solves",
    ),
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `torc` console script."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; osmesa/glfw do not work
    parser = argparse.ArgumentParser(
        prog="torc",
        description="torc: retrieve a target object from clutter with a robot arm. "
        "Each stage (sim, perception, grasp, motion, policy, planner, vlm_gateway) runs "
        "as its own process and talks MessagePack over Zenoh.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (func, add_args, text) in COMMANDS.items():
        module = sys.modules[func.__module__]
        p = sub.add_parser(
            name,
            help=text,
            description=text,
            epilog=getattr(module, "EPILOG", None),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        add_args(p)
        p.set_defaults(func=func)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
