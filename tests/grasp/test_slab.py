"""Slab geometry shared by the single-view generators: intervals, contour quality, hand reach."""

from __future__ import annotations

import numpy as np
import pytest

from services.grasp.hand import HandModel
from services.grasp.slab import HandReach, contour_quality, intervals


def test_two_walls_give_each_wall_and_both_together() -> None:
    """Two 5 mm walls 6 cm apart (a mug's rim) give each wall alone and the 7 cm span."""
    s = np.concatenate([np.linspace(-0.035, -0.030, 4), np.linspace(0.030, 0.035, 4)])
    found = intervals(s, gap_m=0.03, min_m=0.004, max_m=0.072)
    assert found == [
        pytest.approx((-0.035, -0.030)),
        pytest.approx((-0.035, 0.035)),
        pytest.approx((0.030, 0.035)),
    ]
    assert intervals(s, gap_m=0.03, min_m=0.004, max_m=0.06) == [
        pytest.approx((-0.035, -0.030)),
        pytest.approx((0.030, 0.035)),
    ]


def test_holes_narrower_than_a_finger_do_not_split() -> None:
    """A 2 cm hole in a 5 cm face is no gap a finger fits in: one interval, the whole face."""
    s = np.concatenate([np.linspace(-0.025, -0.01, 5), np.linspace(0.01, 0.025, 5)])
    assert intervals(s, gap_m=0.03, min_m=0.004, max_m=0.072) == [pytest.approx((-0.025, 0.025))]
    assert intervals(np.zeros(0), 0.03, 0.004, 0.072) == []


def _square_top(yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """px, py of a 5 x 5 cm grid (2 mm) turned by `yaw_rad`, in a slab frame [m]."""
    g = np.arange(-0.025, 0.0251, 0.002)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return c * u - s * v, s * u + c * v


def test_contour_square_to_the_axis_has_quality_one() -> None:
    """Closing square to a box face gives quality 1; across the corner (45 deg), cos 45."""
    px, py = _square_top(0.0)
    slab = np.abs(px) <= 0.01
    lo, hi = py[slab].min(), py[slab].max()
    assert contour_quality(py, px, lo, hi, 0.014, 0.004) == pytest.approx(1.0)
    px, py = _square_top(np.pi / 4)
    slab = np.abs(px - 0.02) <= 0.003  # a chord across one corner, 3 cm long
    lo, hi = py[slab].min(), py[slab].max()
    q = contour_quality(py, px - 0.02, lo, hi, 0.006, 0.002)
    assert q == pytest.approx(np.cos(np.pi / 4), abs=0.05)


def test_hand_reach_is_read_off_the_urdf_pads(robot) -> None:
    """Pad centre 10.37 cm along hand z, tips 9 mm past it, palm face 3.8 cm before it."""
    reach = HandReach.from_hand(HandModel.from_robot(robot, 0.08, 0.004, 0.10))
    assert reach.pad_centre_z_m == pytest.approx(0.10365, abs=1e-4)
    assert reach.pad_tip_m == pytest.approx(0.00925, abs=1e-4)
    assert reach.palm_gap_m == pytest.approx(0.0377, abs=1e-3)
    assert reach.pad_half_x_m == pytest.approx(0.0088, abs=1e-4)
