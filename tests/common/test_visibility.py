"""One definition of seen / exposed / hidden, and the parts that use it."""

from __future__ import annotations

from services.common.visibility import (
    EXPOSED_MIN_FRACTION,
    HIDDEN_MAX_FRACTION,
    SEEN_MIN_PIXELS,
    is_seen,
    seen_min_pixels,
)
from services.perception.pointcloud import CloudConfig
from services.planner.policies.privileged import VisibilityConfig
from services.sim.generator_config import GeneratorConfig


def test_the_seen_threshold_scales_with_the_image_area():
    assert seen_min_pixels(640, 480) == SEEN_MIN_PIXELS == 30
    assert seen_min_pixels(320, 240) == 8  # 30 / 4, rounded
    assert seen_min_pixels(32, 24) == 1  # never below one pixel
    assert is_seen(30, 640, 480) and not is_seen(29, 640, 480)
    assert is_seen(8, 320, 240) and not is_seen(7, 320, 240)


def test_perception_oracle_and_dataset_share_the_definitions():
    assert CloudConfig().min_pixels_visible == SEEN_MIN_PIXELS
    assert VisibilityConfig().min_fraction == EXPOSED_MIN_FRACTION
    assert GeneratorConfig().max_visible_fraction == HIDDEN_MAX_FRACTION
    # A dataset target starts hidden with a margin below exposure.
    assert HIDDEN_MAX_FRACTION < EXPOSED_MIN_FRACTION
