"""Fixtures of the segmenter's tests: randomly initialised weights, made by a process of
their own (`random_weights.py` says why)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from services.segmenter.grounded_sam2 import ModelPaths, available
from tests.segmenter.random_weights import GDINO_DIR, SAM2_FILE, SAM2_TINY


def needs_gpu_stack() -> None:
    """Skip, saying why, where torch, transformers or sam2 cannot be found."""
    if reason := available():
        pytest.skip(
            f"the segmenter's packages are not installed (make setup GPU_STACK=1): {reason}"
        )


@pytest.fixture(scope="session")
def random_weights(tmp_path_factory) -> ModelPaths:
    """Where the randomly initialised weights lie, as the segmenter's flags name them."""
    needs_gpu_stack()
    root = tmp_path_factory.mktemp("weights")
    subprocess.run([sys.executable, "-m", "tests.segmenter.random_weights", str(root)],
                   check=True, timeout=300)  # fmt: skip
    return ModelPaths(root / GDINO_DIR, root / SAM2_FILE, SAM2_TINY)
