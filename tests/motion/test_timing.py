"""Tests of joint path time parameterisation (services/motion/timing.py)."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ConfigError
from services.motion.timing import PANDA_ACCELERATION_RAD_S2, TimingConfig, time_parameterize
from services.robot.model import load_robot


@pytest.fixture(scope="module")
def limits():
    return load_robot().velocity_limit_rad_s


def _path() -> np.ndarray:
    home = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    return np.array(
        [
            home,
            home + np.array([0.8, 0.3, -0.5, 0.4, 1.0, -0.2, 0.9]),
            home + np.array([1.2, 0.0, 0, 0, 0, 0, 0]),
        ]
    )


def test_velocity_limits_hold_between_waypoints(limits):
    """Linear interpolation of the timed path never exceeds 50 % of the URDF velocities."""
    config = TimingConfig(velocity_scale=0.5)
    timed = time_parameterize(_path(), limits, config)
    velocity = np.diff(timed.q_rad, axis=0) / np.diff(timed.times_s)[:, None]
    assert np.all(np.abs(velocity) <= 0.5 * limits + 1e-9)
    assert np.max(np.abs(velocity) / (0.5 * limits)) > 0.95  # and it is not needlessly slow


def test_waypoints_are_dense_and_times_increase(limits):
    """Waypoints are <= 0.05 rad apart, keep the corners, times start at 0 and increase."""
    path = _path()
    timed = time_parameterize(path, limits, TimingConfig(waypoint_step_rad=0.05))
    assert np.max(np.abs(np.diff(timed.q_rad, axis=0))) <= 0.05 + 1e-12
    assert timed.times_s[0] == 0.0 and np.all(np.diff(timed.times_s) > 0.0)
    for corner in path:
        assert np.min(np.linalg.norm(timed.q_rad - corner, axis=1)) < 1e-12
    assert np.allclose(timed.q_rad[[0, -1]], path[[0, -1]])


def test_acceleration_limits_on_a_straight_path(limits):
    """On a straight path the segment velocities change within the acceleration limits."""
    config = TimingConfig(acceleration_scale=0.3)
    path = _path()[:2]
    timed = time_parameterize(path, limits, config)
    dt = np.diff(timed.times_s)
    velocity = np.diff(timed.q_rad, axis=0) / dt[:, None]
    accel = np.diff(velocity, axis=0) / (0.5 * (dt[:-1] + dt[1:]))[:, None]
    a_max = 0.3 * np.array(PANDA_ACCELERATION_RAD_S2)
    assert np.all(np.abs(accel) <= a_max + 1e-6)
    assert np.all(np.abs(velocity[[0, -1]]) < 0.5 * limits)  # starts and stops slowly


def test_stationary_path_is_one_waypoint(limits):
    """A path that does not move becomes a single waypoint at t = 0."""
    q = np.tile(_path()[0], (3, 1))
    timed = time_parameterize(q, limits, TimingConfig())
    assert timed.times_s.tolist() == [0.0] and timed.q_rad.shape == (1, 7)


def test_bad_scale_is_config_error():
    """A velocity scale above 1 is rejected when the config is built."""
    with pytest.raises(ConfigError):
        TimingConfig(velocity_scale=1.5)
