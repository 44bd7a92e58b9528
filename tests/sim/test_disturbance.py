"""Disturbance: which objects a motion moved or turned without picking them."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ConfigError
from services.sim.disturbance import DisturbanceConfig, disturbed_objects, rotation_angle_rad


def _pose(x: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3] = x
    return T


def test_moved_or_turned_beyond_the_threshold_counts():
    before = {1: _pose(), 2: _pose(), 3: _pose(), 4: _pose()}
    after = {1: _pose(x=0.005), 2: _pose(x=0.02), 3: _pose(yaw_deg=15.0), 4: _pose(yaw_deg=5.0)}
    assert disturbed_objects(before, after, (), DisturbanceConfig()) == (2, 3)


def test_excluded_and_vanished_objects_never_count():
    before = {1: _pose(), 2: _pose(), 3: _pose()}
    after = {1: _pose(x=0.5), 2: _pose(x=0.5)}  # 3 is missing from the end state
    assert disturbed_objects(before, after, {1}, DisturbanceConfig()) == (2,)


def test_thresholds_are_configurable():
    before, after = {1: _pose()}, {1: _pose(x=0.005)}
    assert disturbed_objects(before, after, (), DisturbanceConfig(position_m=0.001)) == (1,)
    with pytest.raises(ConfigError):
        DisturbanceConfig(rotation_deg=0.0)


def test_rotation_angle_of_a_toppled_object():
    R = _pose()[:3, :3]
    toppled = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # 90 deg about x
    assert rotation_angle_rad(R, toppled) == pytest.approx(np.pi / 2)
    assert rotation_angle_rad(R, R) == pytest.approx(0.0, abs=1e-7)
