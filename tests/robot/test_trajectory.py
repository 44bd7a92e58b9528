"""Tests of the executor-side trajectory check (services/robot/trajectory.py)."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import TrajectoryRejected
from services.robot.model import load_robot
from services.robot.trajectory import (
    JointLimits,
    check_trajectory,
    peaks,
    position_range,
    trajectory_spline,
)

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@pytest.fixture(scope="module")
def limits() -> JointLimits:
    return JointLimits.panda(load_robot())


def _line(delta_rad: float, duration_s: float, joint: int = 0, n: int = 11):
    """Rest-to-rest quintic move of one joint by `delta_rad` from HOME, n samples."""
    s = np.linspace(0.0, 1.0, n)
    r = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    q = np.tile(HOME, (n, 1))
    q[:, joint] += delta_rad * r
    return s * duration_s, q


def _rule(excinfo) -> str:
    return excinfo.value.evidence["rule"]


def test_peaks_are_exact_maxima_of_the_spline():
    """The exact peaks match (and bound) a 0.1 ms sampling of the spline's derivatives."""
    t, q = _line(0.7, 1.3, joint=3)
    q[4, 2] += 0.05  # a bump so the extremes fall between samples
    spline = trajectory_spline(t, q)
    dense = np.linspace(0.0, t[-1], 13001)
    p = peaks(spline)
    for order, peak in ((1, p.velocity_rad_s), (2, p.acceleration_rad_s2)):
        sampled = np.abs(spline(dense, order)).max(axis=0)
        assert np.all(sampled <= peak + 1e-9) and np.allclose(sampled, peak, rtol=1e-4)
    lo, hi = position_range(spline)
    assert np.allclose(lo, spline(dense).min(axis=0), atol=1e-9)
    assert np.allclose(hi, spline(dense).max(axis=0), atol=1e-9)


def test_a_trajectory_within_limits_passes(limits):
    """A 0.5 rad quintic move of joint 1 over 2 s returns its spline."""
    t, q = _line(0.5, 2.0)
    spline = check_trajectory(t, q, HOME, limits, 0.01)
    assert spline is not None and np.allclose(spline(t[-1]), q[-1])


@pytest.mark.parametrize(
    ("delta", "duration", "joint", "rule"),
    [
        (1.5, 0.6, 0, "velocity"),  # 4.7 rad/s peak > 2.175
        (0.3, 0.3, 1, "acceleration"),  # 19 rad/s^2 > 7.5
        (1e-4, 0.01, 1, "jerk"),  # 6000 rad/s^3 > 3750 (at 5.8 rad/s^2 < 7.5)
        (2.4, 4.0, 3, "position"),  # joint 4 above its upper limit
    ],
)
def test_each_limit_is_enforced(limits, delta, duration, joint, rule):
    """Over-velocity, -acceleration, -jerk and out-of-range moves are rejected by that rule."""
    t, q = _line(delta, duration, joint)
    with pytest.raises(TrajectoryRejected) as excinfo:
        check_trajectory(t, q, HOME, limits, 0.01)
    assert _rule(excinfo) == rule
    if rule != "position":
        assert excinfo.value.evidence["joint"] == joint + 1
        assert excinfo.value.evidence["value"] > excinfo.value.evidence["limit"]


def test_nan_times_and_start_are_rejected(limits):
    """NaN, a non-zero first time, repeated times and a start off the measured state fail."""
    t, q = _line(0.3, 2.0)
    bad = q.copy()
    bad[5, 2] = np.nan
    cases = [
        ((t, bad, HOME), "finite"),
        ((t + 0.1, q, HOME), "times"),
        ((np.r_[t[:3], t[2:-1]], q, HOME), "times"),
        ((t, q, HOME + 0.02), "start"),
        ((t[:3], q, HOME), "shape"),
    ]
    for (times, samples, measured), rule in cases:
        with pytest.raises(TrajectoryRejected) as excinfo:
            check_trajectory(times, samples, measured, limits, 0.01)
        assert _rule(excinfo) == rule


def test_a_single_sample_is_a_hold(limits):
    """One sample at t = 0 at the measured joints passes with nothing to follow."""
    assert check_trajectory(np.zeros(1), HOME[None, :], HOME, limits, 0.01) is None
