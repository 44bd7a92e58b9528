"""Grounded SAM 2 on the GPU server: Grounding DINO finds boxes by words, SAM 2 masks them.

As in the paper's real system, the image is segmented twice over: once with the target's
description and once with the generic prompt "object". Grounding DINO is the
`transformers` port (it loads IDEA-Research's checkpoints from a local folder, with its
tokenizer); SAM 2 is Meta's `sam2` package (a config inside the package and a checkpoint
file). Weights are read from paths the user gives and never downloaded.

torch, transformers and sam2 are imported when a model is built, so that the service
starts (and says what is missing) on a machine without them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.util import find_spec
from pathlib import Path
from typing import Any

import numpy as np

from protocol.errors import ConfigError
from services.segmenter.compose import ComposeConfig, Composed, Detection, compose, keep_boxes

Box = tuple[float, float, float, float]  # x0, y0, x1, y1 [px]
SAM2_CONFIG = "configs/sam2.1/sam2.1_hiera_s.yaml"  # inside the sam2 package
OBJECT_PROMPT = "object"


@dataclass(frozen=True)
class ModelPaths:
    """Where the weights are.

    Attributes:
        gdino_dir: a Grounding DINO folder as `transformers` saves it (config.json,
            model.safetensors, the processor's and tokenizer's files), e.g. a copy of
            IDEA-Research/grounding-dino-tiny.
        sam2_checkpoint: a SAM 2 checkpoint file (``{"model": state_dict}``), e.g.
            sam2.1_hiera_small.pt.
        sam2_config: the checkpoint's model config, a name inside the sam2 package.
    """

    gdino_dir: Path
    sam2_checkpoint: Path
    sam2_config: str = SAM2_CONFIG

    def missing(self) -> list[str]:
        """What is not where these paths say (empty: all there)."""
        out = []
        if not (self.gdino_dir / "config.json").is_file():
            out.append(f"no Grounding DINO model at {self.gdino_dir} (config.json)")
        if not self.sam2_checkpoint.is_file():
            out.append(f"no SAM 2 checkpoint at {self.sam2_checkpoint}")
        return out


@dataclass(frozen=True)
class DetectConfig:
    """Grounding DINO's thresholds (the Grounded SAM 2 demo's values) and the composition.

    Attributes:
        box_threshold: a box needs at least this score, 0..1.
        text_threshold: a word of the prompt needs at least this score to name a box.
        compose: how the masks become one label image.
    """

    box_threshold: float = 0.35
    text_threshold: float = 0.25
    compose: ComposeConfig = field(default_factory=ComposeConfig)


def prompt_text(words: str) -> str:
    """Grounding DINO's prompt form: lower case, ending with a full stop."""
    text = " ".join(words.lower().split()).rstrip(".")
    return f"{text}."


def available() -> str:
    """ "" when torch, transformers and sam2 are installed; else which are not (found
    without importing them: torch is slow to import, and `GroundedSam2` imports it)."""
    missing = [name for name in ("torch", "transformers", "sam2") if find_spec(name) is None]
    return "" if not missing else "not installed: " + ", ".join(missing)


class GroundedSam2:
    """The two models, loaded once.

    Args:
        paths: the weights.
        device: "cpu", "cuda", "cuda:1", ... or "auto" (cuda when torch sees one).
        config: thresholds.

    Raises:
        ConfigError: a package cannot be imported, a weight is missing or does not load.
    """

    def __init__(self, paths: ModelPaths, device: str = "auto", config: DetectConfig | None = None):
        if missing := paths.missing():
            raise ConfigError("; ".join(missing))
        if reason := available():
            raise ConfigError(f"the segmenter needs the GPU server's packages: {reason}")
        try:
            import torch
            from sam2.build_sam import build_sam2
            from sam2.sam2_image_predictor import SAM2ImagePredictor
            from transformers import AutoModelForZeroShotObjectDetection, AutoProcessor
        except ImportError as exc:
            raise ConfigError(f"the segmenter's packages do not import: {exc}") from exc

        self.config = config or DetectConfig()
        self.device = (
            ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device
        )
        self._torch = torch
        try:
            self._processor = AutoProcessor.from_pretrained(str(paths.gdino_dir))
            detector = AutoModelForZeroShotObjectDetection.from_pretrained(str(paths.gdino_dir))
            self._detector = detector.to(self.device).eval()
            sam = build_sam2(paths.sam2_config, str(paths.sam2_checkpoint), device=self.device)
        except (OSError, ValueError, RuntimeError, KeyError) as exc:
            raise ConfigError(f"cannot load the segmentation models: {exc}") from exc
        self._predictor = SAM2ImagePredictor(sam)
        self.description = (
            f"Grounding DINO ({paths.gdino_dir}) + SAM 2 ({paths.sam2_checkpoint.name}, "
            f"{paths.sam2_config}) on {self.device}"
        )

    def detect(self, rgb: np.ndarray, words: str) -> list[tuple[Box, float]]:
        """Grounding DINO's boxes (x0, y0, x1, y1 [px]) and scores for `words`."""
        h, w = rgb.shape[:2]
        inputs = self._processor(images=rgb, text=prompt_text(words), return_tensors="pt")
        inputs = inputs.to(self.device)
        with self._torch.inference_mode():
            outputs = self._detector(**inputs)
        found: Any = self._processor.post_process_grounded_object_detection(
            outputs,
            inputs["input_ids"],
            threshold=self.config.box_threshold,
            text_threshold=self.config.text_threshold,
            target_sizes=[(h, w)],
        )[0]
        boxes = found["boxes"].float().cpu().numpy().reshape(-1, 4)
        scores = found["scores"].float().cpu().numpy().reshape(-1)
        out: list[tuple[Box, float]] = []
        for box, score in zip(boxes, scores, strict=True):
            x0, y0 = max(0.0, float(box[0])), max(0.0, float(box[1]))
            x1, y1 = min(float(w), float(box[2])), min(float(h), float(box[3]))
            if x1 > x0 and y1 > y0 and np.isfinite(score):
                out.append(((x0, y0, x1, y1), float(np.clip(score, 0.0, 1.0))))
        return out

    def masks(self, rgb: np.ndarray, detections: list[Detection]) -> np.ndarray:
        """SAM 2's mask of each box, NxHxW bool."""
        h, w = rgb.shape[:2]
        if not detections:
            return np.zeros((0, h, w), bool)
        boxes = np.array([d.box_xyxy for d in detections], np.float32)
        with self._torch.inference_mode():
            self._predictor.set_image(rgb)
            masks, _, _ = self._predictor.predict(box=boxes, multimask_output=False)
        return np.asarray(masks).reshape(len(detections), h, w) > 0

    def segment(self, rgb: np.ndarray, target_description: str) -> Composed:
        """The frame's instances, and the one matching `target_description` ("" = none)."""
        detections = [Detection(b, s) for b, s in self.detect(rgb, OBJECT_PROMPT)]
        if target_description.strip():
            detections += [Detection(b, s, True) for b, s in self.detect(rgb, target_description)]
        kept = keep_boxes(detections, self.config.compose)
        return compose(self.masks(rgb, kept), kept, self.config.compose)
