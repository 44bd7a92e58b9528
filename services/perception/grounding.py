"""Which segment is the target: a classical matcher of the description's words.

Without ground truth the executive knows the target only as words ("the small red mug").
`ground` reads the colour word and the size word ("small"/"large") of the description and
scores every segment: its measured colour (the median of its pixels in CIELAB, which keeps
hue apart from the shading that changes lightness) against the colour word's reference,
and, among the segments of that colour, its measured size (the extent of its points) against
the size word, and how box-like its sides are (`boxiness`, from the point normals) against
the kind word (a box, or a round cylinder, mug, bottle or bowl). The best
segment is the target when its colour lies close enough to the word's; otherwise the target
is "not visible". The confidence is how far the best score stands above the second best.

The colour references are the common names' usual RGB values, not the simulator's palette
(a real camera sees other shades); hues are compared by angle, so a darker or lighter shade
of the same hue still matches, and the achromatic words (white, grey, black) by the
lightness of the segment's best-lit pixels (its shaded sides are darker, a white box's as
dark as a grey one's top) and a low chroma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

ACHROMATIC_CHROMA = 10.0  # colour words whose reference has less chroma name no hue

# Colour words -> sRGB reference (0-255). Names the datasets' descriptions use, and a few more.
COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (220, 30, 30),
    "orange": (245, 130, 30),
    "yellow": (240, 215, 50),
    "green": (40, 155, 60),
    "cyan": (30, 190, 205),
    "blue": (40, 90, 215),
    "purple": (140, 75, 180),
    "pink": (240, 130, 180),
    "brown": (130, 80, 40),
    "white": (235, 235, 230),
    "grey": (128, 128, 132),
    "gray": (128, 128, 132),
    "black": (25, 25, 30),
}
SIZES = {"small": -1.0, "tiny": -1.0, "little": -1.0, "large": 1.0, "big": 1.0, "tall": 1.0}
# Kind words -> expected boxiness (1 = flat faces at right angles, 0 = round sides).
KINDS = {"box": 1.0, "cube": 1.0, "cylinder": 0.0, "can": 0.0, "mug": 0.0, "cup": 0.0,
         "bottle": 0.0, "bowl": 0.0}  # fmt: skip


@dataclass(frozen=True)
class GroundingConfig:
    """Settings of the matcher.

    Attributes:
        max_colour_distance: a segment farther than this from the colour word (CIELAB
            distance with hue weighted by angle; 0-100 scale) is not the target.
        size_weight: how much the size rank among the segments of the named colour
            (0 = the smallest, 1 = the largest) counts against the colour distance.
        kind_weight: how much a boxiness unlike the kind word's counts (per unit).
        max_kind_mismatch: a segment whose boxiness differs more from the kind word's is
            not the target (a box is not "the cylinder").
        min_pixels: segments with fewer pixels are not scored.
        lit_percentile: an achromatic word (white, grey, black) is judged by this
            percentile of the segment's lightness, its best-lit pixels: shading only
            darkens, and a white box's shaded side is as dark as a grey one's lit top
            [percent]. Chosen on data/unfiltered (other seeds), not on data/scenes.
    """

    max_colour_distance: float = 28.0
    size_weight: float = 30.0
    kind_weight: float = 30.0
    max_kind_mismatch: float = 0.6
    min_pixels: int = 30
    lit_percentile: float = 90.0


@dataclass(frozen=True)
class Grounding:
    """The matcher's answer.

    Attributes:
        object_id: the segment believed to be the target (0 = not visible).
        confidence: 0..1, how clearly it beats the runner-up (0 when not visible).
        reason: why (for logs and records).
    """

    object_id: int
    confidence: float
    reason: str


def words(description: str) -> tuple[str | None, float, float | None]:
    """The colour word, the size sign (-1 small, +1 large, 0 none) and the kind's expected
    boxiness (None: no kind word the matcher knows) of a description."""
    tokens = [t.strip(".,;:!?").lower() for t in description.split()]
    colour = next((t for t in tokens if t in COLOURS), None)
    size = next((SIZES[t] for t in tokens if t in SIZES), 0.0)
    kind = next((KINDS[t] for t in tokens if t in KINDS), None)
    return colour, size, kind


def boxiness(normals_world: np.ndarray, min_side: int = 20) -> float | None:
    """How box-like a segment's sides are: 1 when every side normal (a normal within 60 deg
    of horizontal) points along one of two perpendicular directions, 0 when they spread
    evenly (a round side); None with fewer than `min_side` side normals (seen from above)."""
    n = np.asarray(normals_world, float)
    side = n[np.abs(n[:, 2]) < 0.5] if len(n) else n
    if len(side) < min_side:
        return None
    angle = 4.0 * np.arctan2(side[:, 1], side[:, 0])  # a box's four faces coincide
    return float(np.hypot(np.cos(angle).mean(), np.sin(angle).mean()))


def _lab(rgb: np.ndarray) -> np.ndarray:
    """CIELAB (L 0-100, a and b about -128..127) of Nx3 uint8 sRGB."""
    lab = cv2.cvtColor(rgb.reshape(-1, 1, 3).astype(np.uint8), cv2.COLOR_RGB2LAB)
    lab = lab.reshape(-1, 3).astype(float)
    return np.column_stack([lab[:, 0] * 100.0 / 255.0, lab[:, 1] - 128.0, lab[:, 2] - 128.0])


def _chroma(lab: np.ndarray) -> float:
    """The chroma of one CIELAB colour, (3,)."""
    return math.hypot(float(lab[1]), float(lab[2]))


def _reference(word: str) -> np.ndarray:
    """CIELAB of colour `word`'s sRGB reference, (3,)."""
    return _lab(np.array([COLOURS[word]], np.uint8))[0]


def achromatic(word: str) -> bool:
    """Whether colour `word` names no hue (white, grey, black)."""
    return _chroma(_reference(word)) < ACHROMATIC_CHROMA


def colour_distance(measured_lab: np.ndarray, word: str) -> float:
    """How far a measured CIELAB colour lies from colour `word` (0 = the same).

    Chromatic words compare hue angle (scaled by the chroma) and chroma, not lightness;
    achromatic ones (white, grey, black) compare lightness and penalise chroma.
    """
    ref = _reference(word)
    ref_chroma, chroma = _chroma(ref), _chroma(measured_lab)
    if achromatic(word):
        return math.hypot(measured_lab[0] - ref[0], 2.0 * chroma)
    dh = abs(math.atan2(measured_lab[2], measured_lab[1]) - math.atan2(ref[2], ref[1]))
    dh = min(dh, 2.0 * math.pi - dh)
    return math.hypot(dh * 60.0, 0.5 * (chroma - ref_chroma))


def ground(
    description: str,
    rgb: np.ndarray,
    labels: np.ndarray,
    extents_m: dict[int, float],
    boxy: dict[int, float | None] | None = None,
    config: GroundingConfig | None = None,
) -> Grounding:
    """The segment that `description` names, among those in `labels`.

    Args:
        description: the target's words, e.g. "the small red mug".
        rgb: HxWx3 uint8 colour image.
        labels: HxW segment ids (0 = none).
        extents_m: segment id -> its size (largest extent of its points) [m].
        boxy: segment id -> its `boxiness` (None or missing: unknown, no kind cue).
        config: thresholds.

    Returns:
        The believed target, or object_id 0 ("not visible") with the reason.
    """
    c = config or GroundingConfig()
    colour, size, kind = words(description)
    boxy = boxy or {}
    found, counts = np.unique(labels[labels > 0], return_counts=True)
    ids = [int(i) for i, n in zip(found, counts, strict=True) if n >= c.min_pixels]
    if not ids:
        return Grounding(0, 0.0, "no segment to match")
    if colour is None:
        return Grounding(0, 0.0, f"no colour word in {description!r}")
    flat, rgb_flat = labels.reshape(-1), rgb.reshape(-1, 3)
    distances = {}
    lit = achromatic(colour)
    for i in ids:
        lab = _lab(rgb_flat[flat == i])
        measured = np.median(lab, axis=0)
        if lit:
            measured[0] = np.percentile(lab[:, 0], c.lit_percentile)
        distance = colour_distance(measured, colour)
        if distance <= c.max_colour_distance:
            distances[i] = distance
    if not distances:
        return Grounding(0, 0.0, f"no {colour} segment in view")
    # The size word tells apart the segments of the named colour: rank them by size.
    by_size = sorted(distances, key=lambda i: extents_m.get(i, 0.0))
    rank = {i: k / max(len(by_size) - 1, 1) for k, i in enumerate(by_size)}  # 0 = smallest
    scores = {}
    for i, d in distances.items():
        score = d + c.size_weight * (rank[i] if size < 0 else 1.0 - rank[i] if size > 0 else 0.0)
        b = boxy.get(i)
        if kind is not None and b is not None:
            if abs(b - kind) > c.max_kind_mismatch:
                continue
            score += c.kind_weight * abs(b - kind)
        scores[i] = score
    if not scores:
        return Grounding(0, 0.0, f"no {colour} segment of that kind in view")
    ranked = sorted(scores, key=scores.__getitem__)
    best = ranked[0]
    if len(ranked) == 1:
        return Grounding(best, 1.0, f"the only {colour} segment")
    margin = scores[ranked[1]] - scores[best]
    confidence = margin / (margin + c.size_weight)
    return Grounding(best, round(confidence, 3), f"best of {len(ranked)} {colour} segments")
