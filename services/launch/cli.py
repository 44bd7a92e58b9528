"""The `torc` command: every user command is a sub-command here."""

from __future__ import annotations

import argparse
import os
import sys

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
        p = sub.add_parser(name, help=text, description=text)
        add_args(p)
        p.set_defaults(func=func)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
