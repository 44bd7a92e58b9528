"""The segmentation backends' names and their launch flags (light: no image libraries).

`segmentation.py` implements them; the `torc` commands take ``--segmentation`` from here
and hand it to the perception process of their manifest.
"""

from __future__ import annotations

import argparse
import dataclasses

from protocol import keys as K
from protocol.errors import ConfigError
from services.launch.manifest import Manifest, ServiceSpec

SEGMENTER_SPEC = ServiceSpec(K.SEGMENTER, "services.segmenter")

BACKENDS = ("gt", "classical", "remote")
GROUNDINGS = ("words", "vlm")


def add_segmentation_arg(parser: argparse.ArgumentParser) -> None:
    """``--segmentation gt|classical|remote`` (default gt), ``--grounding words|vlm``."""
    parser.add_argument(
        "--segmentation", choices=BACKENDS, default="gt",
        help="perception's object masks and target: gt = the simulator's segmentation and "
        "target id; classical = segment the RGB-D image and find the target by its "
        "description, reading no simulator truth; remote = ask the GPU server's segmenter "
        "(Grounding DINO + SAM 2, `python -m services.segmenter`) for both (default gt)",
    )  # fmt: skip
    parser.add_argument(
        "--grounding", choices=GROUNDINGS, default="words",
        help="how perception finds the target without the simulator's ids: words = the "
        "backend's own (the description's colour, size and kind words; the segmenter's "
        "description box with remote); vlm = the VLM gateway points at it (needs a VLM "
        "backend, e.g. Gemini Robotics-ER; default words)",
    )  # fmt: skip


def perception_flags(args: argparse.Namespace) -> tuple[str, ...]:
    """The flags that give `python -m services.perception` the segmentation and grounding of
    `args` (none for the defaults, so that manifests without a perception service work).

    Raises:
        ConfigError: a grounding other than words with the simulator's segmentation.
    """
    segmentation = getattr(args, "segmentation", "gt")
    grounding = getattr(args, "grounding", "words")
    if grounding != "words" and segmentation == "gt":
        raise ConfigError(
            f"--grounding {grounding} needs --segmentation classical or remote: with gt the "
            "target is the simulator's id"
        )
    flags = () if segmentation == "gt" else ("--segmentation", segmentation)
    return flags + (() if grounding == "words" else ("--grounding", grounding))


def with_perception_flags(manifest: Manifest, flags: tuple[str, ...]) -> Manifest:
    """`manifest` with `flags` appended to its perception's arguments; with ``remote``, a
    manifest that starts no segmenter gets one just before perception (the segmenter runs
    beside perception: on the GPU server in the two-host split).

    Raises:
        ConfigError: `flags` is not empty and the manifest starts no perception service.
    """
    out = manifest.with_args(K.PERCEPTION, flags, "pass them to perception's own command line")
    if "remote" not in flags or any(s.name == K.SEGMENTER for s in out.services):
        return out
    at = [s.name for s in out.services].index(K.PERCEPTION)
    services = (*out.services[:at], SEGMENTER_SPEC, *out.services[at:])
    return dataclasses.replace(out, services=services)
