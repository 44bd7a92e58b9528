"""The segmentation backends' names and their launch flags (light: no image libraries).

`segmentation.py` implements them; the `torc` commands take ``--segmentation`` from here
and hand it to the perception process of their manifest.
"""

from __future__ import annotations

import argparse
import dataclasses

from protocol import keys as K
from services.launch.manifest import Manifest, ServiceSpec

SEGMENTER_SPEC = ServiceSpec(K.SEGMENTER, "services.segmenter")

BACKENDS = ("gt", "classical", "remote")


def add_segmentation_arg(parser: argparse.ArgumentParser) -> None:
    """``--segmentation gt|classical|remote`` (default gt)."""
    parser.add_argument(
        "--segmentation", choices=BACKENDS, default="gt",
        help="perception's object masks and target: gt = the simulator's segmentation and "
        "target id; classical = segment the RGB-D image and find the target by its "
        "description, reading no simulator truth; remote = ask the GPU server's segmenter "
        "(Grounding DINO + SAM 2, `python -m services.segmenter`) for both (default gt)",
    )  # fmt: skip


def perception_flags(args: argparse.Namespace) -> tuple[str, ...]:
    """The flags that give `python -m services.perception` the segmentation of `args`
    (none for the default, so that manifests without a perception service still work)."""
    segmentation = getattr(args, "segmentation", "gt")
    return () if segmentation == "gt" else ("--segmentation", segmentation)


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
