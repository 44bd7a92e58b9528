"""When the target counts as seen, exposed or hidden: the definitions every part shares.

Two numbers say how much of an object the scene camera sees: its visible pixel count, and
its visible fraction, the visible pixels over its pixels when rendered alone (privileged:
that needs the true shape and pose).

- Seen (detected): at least `SEEN_MIN_PIXELS` visible pixels in the 640x480 camera image,
  scaled with the image area for other sizes (`seen_min_pixels`). Perception's
  `SceneState.target_visible`, and with it the dependency graph's hidden target node, use
  this; it is the only definition the pipeline can evaluate without privileged state.
- Exposed: seen and a visible fraction of at least `EXPOSED_MIN_FRACTION`. The ORACLE ends
  its pick order when the target is exposed (and graspable): a few dozen pixels tell that
  the target is there, but a grasp from one view needs a good share of its surface. The
  executive still takes the target as soon as the grasp planner finds a grasp on it,
  whatever any policy planned.
- Hidden at the start (a dataset rule): a visible fraction below `HIDDEN_MAX_FRACTION`. It
  is lower than the exposure threshold, so a scene is a retrieval problem (the target is
  not exposed) with a margin that the small per-trial perturbations of the initial state
  (`services.sim.perturb`) do not use up.
"""

from __future__ import annotations

SEEN_MIN_PIXELS = 30  # visible pixels at the reference image size
REFERENCE_IMAGE_PX = (640, 480)  # width, height of the scene camera image
EXPOSED_MIN_FRACTION = 0.5
HIDDEN_MAX_FRACTION = 0.3


def seen_min_pixels(width_px: int, height_px: int, min_pixels: int = SEEN_MIN_PIXELS) -> int:
    """The seen threshold [px] for a `width_px` x `height_px` image (at least 1)."""
    ref_w, ref_h = REFERENCE_IMAGE_PX
    return max(1, round(min_pixels * width_px * height_px / (ref_w * ref_h)))


def is_seen(visible_px: int, width_px: int, height_px: int) -> bool:
    """Whether an object with `visible_px` pixels in such an image counts as seen."""
    return visible_px >= seen_min_pixels(width_px, height_px)
