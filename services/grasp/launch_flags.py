"""``--grasp-processes N`` of `torc demo` and `torc up`: handed to the manifest's grasp
service as ``--processes N`` (light: imports no planner)."""

from __future__ import annotations

import argparse

from protocol import keys as K
from services.launch import flags
from services.launch.manifest import Manifest


def add_grasp_processes_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--grasp-processes", type=flags.positive_int, default=1, metavar="N",
        help="plan each scene's objects in N grasp worker processes (default 1); the same "
        "grasps, sooner where cores are free and a scene has many objects "
        "(`python -m services.grasp --processes`)",
    )  # fmt: skip


def with_grasp_processes(manifest: Manifest, args: argparse.Namespace) -> Manifest:
    """`manifest` with its grasp service given ``--processes N`` when N > 1.

    Raises:
        ConfigError: N > 1 and the manifest starts no grasp service.
    """
    n = getattr(args, "grasp_processes", 1)
    extra = ("--processes", str(n)) if n > 1 else ()
    return manifest.with_args(K.GRASP, extra, "give its grasp service --processes instead")
