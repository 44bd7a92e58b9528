"""Tests of joint path time parameterisation (services/motion/timing.py)."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ConfigError
from services.motion.timing import (
    PANDA_ACCELERATION_RAD_S2,
    PANDA_JERK_RAD_S3,
    TimingConfig,
    polyline_distance,
    time_parameterize,
)
from services.robot.model import load_robot
from services.robot.trajectory import JointLimits, check_trajectory, trajectory_spline

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def _path() -> np.ndarray:
    return np.array(
        [
            HOME,
            HOME + np.array([0.8, 0.3, -0.5, 0.4, 1.0, -0.2, 0.9]),
            HOME + np.array([1.2, 0.0, 0, 0, 0, 0, 0]),
        ]
    )


def _random_paths(robot, n: int, seed: int = 0) -> list[np.ndarray]:
    """Random polylines inside the joint limits: 2-6 vertices up to 0.8 rad apart per joint,
    some with sharp corners, some with many short steps (as a Cartesian line gives)."""
    rng = np.random.default_rng(seed)
    lo, hi = robot.lower_rad + 0.1, robot.upper_rad - 0.1
    paths = []
    for i in range(n):
        start = rng.uniform(lo, hi)
        if i % 3 == 2:  # a smooth curve of 40 short steps
            s = np.linspace(0.0, 1.0, 40)[:, None]
            bend = rng.uniform(-0.3, 0.3, 7)
            q = start + s * rng.uniform(-0.6, 0.6, 7) + np.sin(np.pi * s) * bend
        else:
            q = start + np.cumsum(rng.uniform(-0.8, 0.8, (rng.integers(2, 7), 7)), axis=0)
            q = np.vstack([start, q])
        paths.append(np.clip(q, lo, hi))
    return paths


def _sampled_derivatives(times: np.ndarray, q: np.ndarray, dt: float = 1e-3):
    """Finite-difference velocity, acceleration and jerk of the trajectory at 1 kHz, as a
    controller sampling it would see them."""
    spline = trajectory_spline(times, q)
    x = spline(np.arange(0.0, times[-1], dt))
    v = np.diff(x, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return v, a, np.diff(a, axis=0) / dt


def test_random_paths_stay_within_every_scaled_limit(robot):
    """On 12 random paths the 1 kHz finite differences of the trajectory stay within the
    scaled velocity, acceleration and jerk limits, and the planner is not needlessly slow."""
    config = TimingConfig(velocity_scale=0.5, acceleration_scale=0.3, jerk_scale=0.1)
    v_max = 0.5 * robot.velocity_limit_rad_s
    a_max = 0.3 * np.array(PANDA_ACCELERATION_RAD_S2)
    j_max = 0.1 * np.array(PANDA_JERK_RAD_S3)
    for path in _random_paths(robot, 12):
        timed = time_parameterize(path, robot.velocity_limit_rad_s, config)
        v, a, j = _sampled_derivatives(timed.times_s, timed.q_rad)
        assert np.all(np.abs(v) <= v_max * (1 + 1e-6))
        assert np.all(np.abs(a) <= a_max * (1 + 1e-3))
        assert np.all(np.abs(j) <= j_max * (1 + 1e-3))
        usage = max(np.max(np.abs(v) / v_max), np.max(np.abs(a) / a_max))
        assert usage > 0.8  # some limit is nearly reached: time-optimal up to the slowdown


def test_the_controller_check_accepts_every_planned_trajectory(robot):
    """What the planner makes passes the executor's check (unscaled limits) from its start."""
    limits = JointLimits.panda(robot)
    for path in _random_paths(robot, 6, seed=1):
        timed = time_parameterize(path, robot.velocity_limit_rad_s, TimingConfig())
        assert check_trajectory(timed.times_s, timed.q_rad, path[0], limits, 1e-9) is not None


def test_the_trajectory_stays_on_the_checked_path(robot):
    """Every 1 kHz point of the trajectory lies within `path_tolerance_rad` of the input
    polyline, sharp corners included, and it starts and ends exactly at the path's ends."""
    config = TimingConfig(path_tolerance_rad=5e-4)
    for path in [_path(), *_random_paths(robot, 9, seed=2)]:
        timed = time_parameterize(path, robot.velocity_limit_rad_s, config)
        spline = trajectory_spline(timed.times_s, timed.q_rad)
        points = spline(np.arange(0.0, timed.duration_s, 1e-3))
        assert polyline_distance(points, path).max() <= 5e-4
        assert timed.path_deviation_rad <= 5e-4
        assert np.array_equal(timed.q_rad[[0, -1]], path[[0, -1]])


def test_jerk_limit_slows_the_trajectory_down(robot):
    """A 10x tighter jerk limit makes the same path slower by the cube-root rule (k^3)."""
    path = _path()[:2]
    loose = time_parameterize(path, robot.velocity_limit_rad_s, TimingConfig(jerk_scale=1.0))
    tight = time_parameterize(path, robot.velocity_limit_rad_s, TimingConfig(jerk_scale=0.01))
    assert tight.slowdown > 1.0 and tight.duration_s > loose.duration_s
    _, _, j = _sampled_derivatives(tight.times_s, tight.q_rad)
    assert np.all(np.abs(j) <= 0.01 * np.array(PANDA_JERK_RAD_S3) * (1 + 1e-3))


def test_samples_start_at_zero_and_increase(robot):
    """Samples are ~10 ms apart, times start at 0 and increase strictly."""
    timed = time_parameterize(_path(), robot.velocity_limit_rad_s, TimingConfig())
    dt = np.diff(timed.times_s)
    assert timed.times_s[0] == 0.0 and np.all(dt > 0.0)
    assert np.max(dt) <= 0.01 * timed.slowdown + 1e-9


def test_stationary_path_is_one_sample(robot):
    """A path that does not move becomes a single sample at t = 0."""
    q = np.tile(_path()[0], (3, 1))
    timed = time_parameterize(q, robot.velocity_limit_rad_s, TimingConfig())
    assert timed.times_s.tolist() == [0.0] and timed.q_rad.shape == (1, 7)


def test_bad_scale_is_config_error():
    """A velocity scale above 1 or a jerk scale of 0 is rejected when the config is built."""
    with pytest.raises(ConfigError):
        TimingConfig(velocity_scale=1.5)
    with pytest.raises(ConfigError):
        TimingConfig(jerk_scale=0.0)


def _every_segment_distance_reference(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Each point's distance to every segment, then the smallest: the computation that
    `polyline_distance` prunes (as it was before the pruning)."""
    a = polyline[:-1] if len(polyline) > 1 else polyline
    d = np.diff(polyline, axis=0) if len(polyline) > 1 else np.zeros_like(polyline)
    dd = np.maximum(np.einsum("nd,nd->n", d, d), 1e-300)
    p = points[:, None, :] - a[None]
    u = np.clip(np.einsum("mnd,nd->mn", p, d) / dd, 0.0, 1.0)
    r = p - u[..., None] * d[None]
    return np.sqrt(np.einsum("mnd,mnd->mn", r, r).min(axis=1))


@pytest.mark.parametrize("spread", [1e-6, 1e-3, 0.1, 3.0])
def test_pruned_polyline_distance_equals_every_segment_bit_for_bit(spread):
    """Skipping the segments that cannot be nearest changes no distance, not even in the
    last bit: for points on, near and far from polylines of 1 to 120 vertices, some
    folding back on themselves, and across the chunk boundaries."""
    rng = np.random.default_rng(int(spread * 1e6))
    for _ in range(40):
        n, m = int(rng.integers(1, 120)), int(rng.integers(1, 1500))
        step = rng.normal(size=(n, 7)) * rng.uniform(0.001, 1.0)
        polyline = np.cumsum(step, axis=0) + rng.uniform(-3.0, 3.0, 7)
        if n > 3 and rng.random() < 0.3:  # back along itself
            polyline = np.vstack([polyline, polyline[-2::-1]])
        seg = rng.integers(0, len(polyline), m)
        nxt = np.minimum(seg + 1, len(polyline) - 1)
        on_path = polyline[seg] + rng.uniform(0, 1, (m, 1)) * (polyline[nxt] - polyline[seg])
        points = on_path + rng.normal(size=(m, 7)) * spread
        got = polyline_distance(points, polyline, chunk=int(rng.integers(1, 700)))
        assert np.array_equal(got, _every_segment_distance_reference(points, polyline))
