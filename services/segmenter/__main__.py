"""``python -m services.segmenter``: the GPU server's segmentation service (Grounded SAM 2)."""

import argparse
import os
import sys
from pathlib import Path

from services.common.runtime import service_main
from services.segmenter.compose import ComposeConfig
from services.segmenter.grounded_sam2 import SAM2_CONFIG, DetectConfig, GroundedSam2, ModelPaths
from services.segmenter.service import SegmenterService

WEIGHTS_ENV = "TORC_WEIGHTS"
DEFAULT_WEIGHTS = Path.home() / ".cache" / "torc" / "weights"
GDINO_DIR, SAM2_FILE = "grounding-dino-tiny", "sam2.1_hiera_small.pt"


def add_args(parser: argparse.ArgumentParser) -> None:
    weights = Path(os.environ.get(WEIGHTS_ENV, DEFAULT_WEIGHTS))
    d, c = DetectConfig(), ComposeConfig()
    parser.add_argument(
        "--weights", type=Path, default=weights,
        help=f"folder holding {GDINO_DIR}/ and {SAM2_FILE} (default ${WEIGHTS_ENV} or "
        f"{DEFAULT_WEIGHTS})",
    )  # fmt: skip
    parser.add_argument(
        "--gdino", type=Path, default=None,
        help=f"Grounding DINO folder as transformers saves it (default WEIGHTS/{GDINO_DIR})",
    )  # fmt: skip
    parser.add_argument(
        "--sam2-checkpoint", type=Path, default=None,
        help=f"SAM 2 checkpoint file (default WEIGHTS/{SAM2_FILE})",
    )  # fmt: skip
    parser.add_argument(
        "--sam2-config", default=SAM2_CONFIG,
        help=f"the checkpoint's config inside the sam2 package (default {SAM2_CONFIG})",
    )  # fmt: skip
    parser.add_argument(
        "--device", default="auto", help="cpu, cuda, cuda:N or auto (default auto: cuda if any)"
    )
    parser.add_argument(
        "--box-threshold", type=float, default=d.box_threshold,
        help=f"Grounding DINO box score threshold (default {d.box_threshold})",
    )  # fmt: skip
    parser.add_argument(
        "--text-threshold", type=float, default=d.text_threshold,
        help=f"Grounding DINO word score threshold (default {d.text_threshold})",
    )  # fmt: skip
    parser.add_argument(
        "--min-pixels", type=int, default=c.min_pixels,
        help=f"drop a mask keeping fewer pixels (default {c.min_pixels})",
    )  # fmt: skip


def build(args: argparse.Namespace) -> SegmenterService:
    paths = ModelPaths(
        gdino_dir=args.gdino or args.weights / GDINO_DIR,
        sam2_checkpoint=args.sam2_checkpoint or args.weights / SAM2_FILE,
        sam2_config=args.sam2_config,
    )
    config = DetectConfig(
        box_threshold=args.box_threshold,
        text_threshold=args.text_threshold,
        compose=ComposeConfig(min_pixels=args.min_pixels),
    )
    return SegmenterService(lambda: GroundedSam2(paths, args.device, config), args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc segmentation service (Grounded SAM 2)", build, add_args))
