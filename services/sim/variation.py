"""The flags that vary a trial's world: initial-pose perturbation and depth noise.

One definition for `python -m services.sim`, `torc bench`, `torc cell` and `torc demo`: the
commands parse the same flags (each with its own defaults) and hand them on to the
simulator process of their manifest with `with_sim_flags`. (Perception's ``--segmentation``
travels the same way: `services.perception.backends`.)
"""

from __future__ import annotations

import argparse
import math

from protocol import keys as K
from protocol.errors import ConfigError
from services.launch.manifest import Manifest
from services.sim.depth_noise import DEPTH_NOISE_MODELS, DepthNoiseConfig
from services.sim.perturb import PerturbConfig


def add_variation_args(
    parser: argparse.ArgumentParser, perturb_mm: float, perturb_deg: float, why: str = ""
) -> None:
    """`--perturb-mm`, `--perturb-deg` and `--depth-noise`, with these defaults.

    Args:
        parser: the command's parser.
        perturb_mm: default half-range of each object's planar shift [mm].
        perturb_deg: default half-range of each object's yaw [deg].
        why: appended to the perturbation help (why the command has these defaults).
    """
    parser.add_argument(
        "--perturb-mm", type=float, default=perturb_mm, metavar="MM",
        help="each trial shifts every object by up to +-MM in x and y, drawn from the episode "
        f"seed, then settles the scene; 0 keeps the scene file's poses (default {perturb_mm:g})"
        + why,
    )  # fmt: skip
    parser.add_argument(
        "--perturb-deg", type=float, default=perturb_deg, metavar="DEG",
        help="each trial also turns every object by up to +-DEG about the vertical "
        f"(default {perturb_deg:g})",
    )  # fmt: skip
    parser.add_argument(
        "--depth-noise", choices=DEPTH_NOISE_MODELS, default="none",
        help="depth sensor model: kinect = Nguyen et al. 2012 axial and lateral noise, "
        "projector shadows, grazing and random dropout (default none: exact depth)",
    )  # fmt: skip


def variation_configs(args: argparse.Namespace) -> tuple[PerturbConfig, DepthNoiseConfig]:
    """The simulator's perturbation and noise settings from parsed flags.

    Raises:
        ConfigError: a negative or non-finite magnitude.
    """
    for flag, value in (("--perturb-mm", args.perturb_mm), ("--perturb-deg", args.perturb_deg)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"{flag} must be a finite number >= 0, got {value}")
    return (
        PerturbConfig(shift_m=args.perturb_mm / 1000.0, yaw_deg=args.perturb_deg),
        DepthNoiseConfig(model=args.depth_noise),
    )


def sim_flags(args: argparse.Namespace) -> tuple[str, ...]:
    """The flags that give `python -m services.sim` the same settings as `args` (validated)."""
    variation_configs(args)
    return (
        "--perturb-mm", repr(float(args.perturb_mm)),
        "--perturb-deg", repr(float(args.perturb_deg)),
        "--depth-noise", args.depth_noise,
    )  # fmt: skip


def with_sim_flags(manifest: Manifest, flags: tuple[str, ...]) -> Manifest:
    """`manifest` with `flags` appended to its simulator's arguments (later flags win).

    Raises:
        ConfigError: `flags` is not empty and the manifest starts no simulator.
    """
    return manifest.with_args(K.SIM, flags, "pass them to the simulator's own command line")
