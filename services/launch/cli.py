"""The `torc` command: every user command is a sub-command here."""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import sys

# name -> (module, its run function, its argument function, one-line help). A command's
# module is imported only when that command runs (or shows its own --help), so that
# `torc --help` loads neither MuJoCo nor Zenoh.
COMMANDS = {
    "demo": (
        "services.launch.demo",
        "cmd_demo",
        "add_demo_args",
        "run one episode on the bundled demo scene, headless",
    ),
    "episode": (
        "services.launch.episode",
        "cmd_episode",
        "add_episode_args",
        "run one episode on a cell that is already up (e.g. after `torc up`)",
    ),
    "replay": (
        "services.record.replay",
        "cmd_replay",
        "add_replay_args",
        "play a recorded episode back onto a bus, or ask a policy about its recorded steps",
    ),
    "policy": (
        "services.launch.policy",
        "cmd_policy",
        "add_policy_args",
        "list the live selection policies, or switch the planner's active one",
    ),
    "up": (
        "services.launch.up",
        "cmd_up",
        "add_up_args",
        "start a router and every service, until Ctrl-C",
    ),
    "status": (
        "services.launch.up",
        "cmd_status",
        "add_status_args",
        "list live services and their health",
    ),
    "router": (
        "services.launch.up",
        "cmd_router",
        "add_router_args",
        "run a Zenoh router only (robot PC)",
    ),
    "secure": (
        "services.launch.secure",
        "cmd_secure",
        "add_secure_args",
        "create the CA, host certificates, role logins and Zenoh configs of a secured cell",
    ),
    "bench": (
        "services.bench.runner",
        "cmd_bench",
        "add_bench_args",
        "run selection policies on the scene dataset; JSONL per episode, HTML report",
    ),
    "cell": (
        "services.bench.cell_cmd",
        "cmd_cell",
        "add_cell_args",
        "start benchmark cells on this host that join a `torc bench --listen|--connect` run",
    ),
    "vlm": (
        "services.vlm_gateway.cli",
        "cmd_vlm",
        "add_vlm_cli_args",
        "inspect, export and import the VLM gateway's answer cache",
    ),
    "dataset": (
        "services.bench.dataset",
        "cmd_dataset",
        "add_dataset_args",
        "generate cluttered scenes, prune them and keep those the ORACLE solves",
    ),
}


def _chosen(argv: list[str]) -> str | None:
    """The command named in `argv` (its first word that is a command), if any."""
    return next((a for a in argv if a in COMMANDS), None)


def version() -> str:
    """The installed torc distribution's version (what the services' health replies say)."""
    try:
        return importlib.metadata.version("torc")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed; `pip install -e .` installs it)"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `torc` console script."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; osmesa/glfw do not work
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(
        prog="torc",
        description="torc: retrieve a target object from clutter with a robot arm. "
        "Each stage (sim, perception, grasp, motion, policy, planner, vlm_gateway) runs "
        "as its own process and talks MessagePack over Zenoh.",
    )
    parser.add_argument("--version", action="version", version=f"torc {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = _chosen(argv)
    for name, (module_name, run, add_args, text) in COMMANDS.items():
        if name != chosen:
            sub.add_parser(name, help=text, description=text)
            continue
        module = importlib.import_module(module_name)
        p = sub.add_parser(
            name,
            help=text,
            description=text,
            epilog=getattr(module, "EPILOG", None),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        getattr(module, add_args)(p)
        p.set_defaults(func=getattr(module, run))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
