"""`benchmarks.segmentation_accuracy --backend remote`: the segmenter it starts (random
weights) is asked over the bus for a dataset frame, and the frame is scored."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from services.launch.supervisor import REPO_ROOT

pytestmark = pytest.mark.slow


def test_the_remote_backend_is_scored_on_a_dataset_frame(random_weights):
    flags = ["--gdino", str(random_weights.gdino_dir),
             "--sam2-checkpoint", str(random_weights.sam2_checkpoint),
             "--sam2-config", random_weights.sam2_config, "--device", "cpu"]  # fmt: skip
    run = subprocess.run(
        [sys.executable, "-m", "benchmarks.segmentation_accuracy", "--backend", "remote",
         "--limit", "1", "--", *flags],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert re.search(r"^segmenter: Grounding DINO .* on cpu", run.stdout, re.MULTILINE)
    assert re.search(r"^clutter_0000  \d+/\d+/\d+ ", run.stdout, re.MULTILINE)
    summary = re.search(
        r"^remote segmenter: (\d+) objects, (\d+) segments; .* time/frame median \d+ ms.*"
        r"target label on the true target in [01] of 1 frames$",
        run.stdout,
        re.MULTILINE,
    )
    assert summary and int(summary.group(1)) > 0, run.stdout
