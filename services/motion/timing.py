"""Time parameterisation of joint paths within the Panda's velocity, acceleration and jerk
limits, by toppra (time-optimal path parameterisation, reachability analysis).

1. The collision-checked path (a polyline of joint waypoints) is cut at its sharp corners
   (unit direction change over `stop_turn`): the arm stops there, as a spline would round
   them too far. Each piece is densified so no joint moves more than `waypoint_step_rad`
   between waypoints, and a cubic spline in arc length s is fitted through the densified
   waypoints (`toppra.SplineInterpolator`). Where that spline leaves the polyline by more
   than half of `path_tolerance_rad` (it rounds the remaining gentle corners, by about
   0.15 x step x turn), waypoints are added ever closer to the corners (a graded mesh:
   each grade halves the spacing next to a corner) and the spline fitted again.
2. toppra finds the fastest s(t) along each piece's spline, at rest at both ends, within
   the scaled joint velocity and acceleration limits.
3. The result is sampled every `sample_period_s`; the trajectory that the executor runs is
   the C2 cubic spline in time through those samples (`services/robot/trajectory.py`).
   Its exact peak velocity, acceleration and jerk are computed piece by piece; toppra
   bounds neither jerk nor what happens between its grid points, so the whole trajectory
   is then slowed down uniformly by the smallest k >= 1 that brings all three within the
   scaled limits (t -> k t divides velocity by k, acceleration by k^2 and jerk by k^3, and
   the clamped spline through the same samples at the scaled times is exactly the slowed
   trajectory).
4. The final spline is sampled at 1 kHz and its distance to the polyline measured
   (`TimedPath.path_deviation_rad`); more than `path_tolerance_rad` is a `PlanningFailed`.

The bound relied on: every configuration of the executed trajectory lies within
`path_tolerance_rad` (Euclidean, joint space) of the collision-checked polyline. A joint
displacement dq moves any point of the arm by at most sum_j |dq_j| r_j <= |dq| sqrt(sum r_j^2),
with r_j the point's distance from joint axis j; taking r_j < 1.2 m (the Panda reaches
0.855 m from its shoulder, plus hand and a held object; an estimate, not measured), that is
at most 1.2 * sqrt(7) * tolerance = 3.2 m/rad * tolerance: 1.6 mm for the default
0.5 mrad, under the 3 mm grasp-line margin and the 1 cm global-motion margin. The check
in step 4 is sampled (1 kHz), not a proof between samples.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from protocol.errors import ConfigError, InvalidRequest, PlanningFailed
from services.robot.trajectory import (
    PANDA_ACCELERATION_RAD_S2,
    PANDA_JERK_RAD_S3,
    peaks,
    trajectory_spline,
)

__all__ = [
    "PANDA_ACCELERATION_RAD_S2",
    "PANDA_JERK_RAD_S3",
    "TimedPath",
    "TimingConfig",
    "densify",
    "polyline_distance",
    "time_parameterize",
]

MAX_REFINEMENTS = 4  # rounds of 2 more corner grades while the spline rounds them too far
CHECK_PERIOD_S = 1e-3  # sampling of the final spline for the deviation check [s] (1 kHz)


@dataclass(frozen=True)
class TimingConfig:
    """Limits of the time parameterisation.

    Attributes:
        velocity_scale: fraction of the URDF velocity limits used (0, 1].
        acceleration_scale: fraction of the datasheet acceleration limits used (0, 1].
        jerk_scale: fraction of the datasheet jerk limits used (0, 1].
        acceleration_rad_s2: per-joint acceleration limits before scaling [rad/s^2].
        jerk_rad_s3: per-joint jerk limits before scaling [rad/s^3].
        waypoint_step_rad: largest per-joint change between the spline's waypoints [rad].
        path_tolerance_rad: largest distance of the trajectory from the checked path [rad].
        sample_period_s: time between the trajectory's samples [s].
        stop_turn: change of the path's unit direction (joint space) at a waypoint above
            which the trajectory stops there rather than rounding the corner.
    """

    velocity_scale: float = 0.5
    acceleration_scale: float = 0.3
    # 10 % of the datasheet (torc's choice): the scaled acceleration is still reached in
    # <= 6 ms, so jerk binds only on short moves (the extraction lift).
    jerk_scale: float = 0.1
    acceleration_rad_s2: tuple[float, ...] = PANDA_ACCELERATION_RAD_S2
    jerk_rad_s3: tuple[float, ...] = PANDA_JERK_RAD_S3
    waypoint_step_rad: float = 0.05
    # 0.5 mrad moves no point of the arm more than 1.6 mm (module docstring).
    path_tolerance_rad: float = 5e-4
    # 100 Hz: a 5 s motion is 500 samples (28 kB); the executor interpolates at its rate.
    sample_period_s: float = 0.01
    # ~29 deg: a spline rounds a corner by ~0.15 x knot spacing x turn, so sharper corners
    # would need a deep graded mesh (and nearly stop anyway); the arm stops there instead.
    stop_turn: float = 0.5

    def __post_init__(self) -> None:
        for name in ("velocity_scale", "acceleration_scale", "jerk_scale"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ConfigError(f"{name} must be in (0, 1]", field=name, value=value)
        for name in ("waypoint_step_rad", "path_tolerance_rad", "sample_period_s", "stop_turn"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0", field=name, value=getattr(self, name))
        for name in ("acceleration_rad_s2", "jerk_rad_s3"):
            values = getattr(self, name)
            if len(values) != 7 or min(values) <= 0.0:
                raise ConfigError(f"{name} needs 7 positive values", field=name)


@dataclass(frozen=True)
class TimedPath:
    """Samples of a joint trajectory; it is the clamped C2 cubic spline through them.

    Attributes:
        times_s: sample times from 0 [s], (N,), strictly increasing.
        q_rad: joint samples [rad], (N, 7).
        path_deviation_rad: largest distance of the trajectory from the input path [rad].
        slowdown: the uniform time scaling k >= 1 applied after toppra for jerk and the
            limits between toppra's grid points.
    """

    times_s: np.ndarray
    q_rad: np.ndarray
    path_deviation_rad: float = 0.0
    slowdown: float = 1.0

    @property
    def duration_s(self) -> float:
        """Time of the last sample [s]."""
        return float(self.times_s[-1])


def time_parameterize(
    q_rad: np.ndarray, velocity_limit_rad_s: np.ndarray, config: TimingConfig
) -> TimedPath:
    """A trajectory along `q_rad` from rest to rest within the scaled limits.

    Args:
        q_rad: joint path [rad], (N, 7), N >= 1, collision-checked as a polyline.
        velocity_limit_rad_s: unscaled per-joint velocity limits [rad/s], (7,).
        config: scaling, spacing and tolerance.

    Returns:
        The samples; a single sample at t = 0 when the path does not move.

    Raises:
        InvalidRequest: the path is not a finite (N, 7) array.
        PlanningFailed: toppra found no parameterisation, or the spline cannot be kept
            within `path_tolerance_rad` of the path.
    """
    q_rad = np.asarray(q_rad, float)
    if q_rad.ndim != 2 or q_rad.shape[0] < 1 or not np.all(np.isfinite(q_rad)):
        raise InvalidRequest("q_rad must be a finite (N, D) array with N >= 1", shape=q_rad.shape)
    v_max = config.velocity_scale * np.asarray(velocity_limit_rad_s, float)
    a_max = config.acceleration_scale * np.asarray(config.acceleration_rad_s2, float)
    j_max = config.jerk_scale * np.asarray(config.jerk_rad_s3, float)
    if v_max.shape != (q_rad.shape[1],) or q_rad.shape[1] != 7:
        raise InvalidRequest("one velocity limit per joint, 7 joints", joints=q_rad.shape[1])
    polyline = _drop_repeats(q_rad)
    if len(polyline) == 1:
        return TimedPath(np.zeros(1), polyline)

    constraints = [
        toppra.constraint.JointVelocityConstraint(np.column_stack([-v_max, v_max])),
        toppra.constraint.JointAccelerationConstraint(np.column_stack([-a_max, a_max])),
    ]
    times, samples = np.zeros(1), polyline[:1]
    for piece in _split_at_sharp_corners(polyline, config.stop_turn):
        t, q = _toppra_samples(_spline_along(piece, config), constraints, config.sample_period_s)
        q[[0, -1]] = piece[[0, -1]]  # exactly the path's vertices, not the spline's rounding
        times = np.concatenate([times, times[-1] + t[1:]])
        samples = np.vstack([samples, q[1:]])
    p = peaks(trajectory_spline(times, samples))
    k = max(
        1.0,
        float(np.max(p.velocity_rad_s / v_max)),
        float(np.max(p.acceleration_rad_s2 / a_max)) ** 0.5,
        float(np.max(p.jerk_rad_s3 / j_max)) ** (1.0 / 3.0),
    )
    times = k * times
    spline = trajectory_spline(times, samples)
    check_t = np.linspace(0.0, times[-1], int(np.ceil(times[-1] / CHECK_PERIOD_S)) + 1)
    deviation = float(polyline_distance(spline(check_t), polyline).max())
    if deviation > config.path_tolerance_rad:
        raise PlanningFailed(
            "timing: the timed trajectory leaves the checked path",
            deviation_rad=deviation,
            path_tolerance_rad=config.path_tolerance_rad,
        )
    return TimedPath(times, samples, deviation, k)


def _split_at_sharp_corners(polyline: np.ndarray, stop_turn: float) -> list[np.ndarray]:
    """The polyline cut at each vertex where its unit direction changes by more than
    `stop_turn` (a spline would round such a corner by more than the tolerance allows
    unless its knots were very dense there): the trajectory stops at those vertices."""
    u = np.diff(polyline, axis=0)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    turn = np.linalg.norm(np.diff(u, axis=0), axis=1)  # at vertices 1 .. N-2
    cuts = [0, *(np.flatnonzero(turn > stop_turn) + 1).tolist(), len(polyline) - 1]
    return [polyline[a : b + 1] for a, b in itertools.pairwise(cuts)]


def _spline_along(polyline: np.ndarray, config: TimingConfig) -> toppra.SplineInterpolator:
    """Cubic spline in arc length through the densified polyline, within half the path
    tolerance of it: where it rounds a corner too far, waypoints are added ever closer to
    the corners (each grade halves the spacing next to them, about a 4x smaller rounding)."""
    for grades in range(0, 2 * MAX_REFINEMENTS + 1, 2):
        q = _graded_waypoints(polyline, config.waypoint_step_rad, grades)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
        path = toppra.SplineInterpolator(s, q)
        fine = np.linspace(0.0, s[-1], 8 * len(s))
        if polyline_distance(path(fine), polyline).max() <= 0.5 * config.path_tolerance_rad:
            return path
    raise PlanningFailed(
        "timing: the spline through the path rounds its corners too far",
        path_tolerance_rad=config.path_tolerance_rad,
        grades=grades,
    )


def _graded_waypoints(polyline: np.ndarray, step_rad: float, grades: int) -> np.ndarray:
    """`densify(polyline, step_rad)` plus, beside each interior vertex, waypoints at
    step_rad / 2, / 4, ... / 2^grades from it (per-joint distance)."""
    rows = [polyline[:1]]
    last = len(polyline) - 2
    for i, (a, b) in enumerate(itertools.pairwise(polyline)):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / step_rad)))
        u = [np.arange(1, n + 1) / n]
        first = step_rad / np.max(np.abs(b - a)) * 0.5 ** np.arange(1, grades + 1)
        first = first[first < min(1.0 / n, 0.5)]
        if i > 0:  # a is an interior vertex
            u.append(first)
        if i < last:  # b is an interior vertex
            u.append(1.0 - first)
        u_all = np.unique(np.concatenate(u))
        rows.append(a + u_all[:, None] * (b - a))
    return np.vstack(rows)


def _toppra_samples(
    path: toppra.SplineInterpolator, constraints: list, period_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Time-optimal rest-to-rest motion along `path`, sampled every ~`period_s` [s]."""
    knots = np.asarray(path.ss_waypoints, float)
    # The spline's knots (<= `waypoint_step_rad` apart) and at least 50 points: toppra
    # holds the limits at grid points; between them the final check and slowdown do.
    gridpoints = np.union1d(knots, np.linspace(knots[0], knots[-1], 50))
    timed = toppra.algorithm.TOPPRA(constraints, path, gridpoints=gridpoints).compute_trajectory(
        0.0, 0.0
    )
    if timed is None:
        raise PlanningFailed("timing: toppra found no parameterisation", waypoints=len(knots))
    n = max(2, int(np.ceil(timed.duration / period_s)) + 1)
    times = np.linspace(0.0, timed.duration, n)
    return times, timed(times)


def _drop_repeats(q: np.ndarray) -> np.ndarray:
    moved = np.concatenate([[True], np.linalg.norm(np.diff(q, axis=0), axis=1) > 1e-9])
    return q[moved]


def polyline_distance(points: np.ndarray, polyline: np.ndarray, chunk: int = 512) -> np.ndarray:
    """Euclidean distance of each point to the polyline (its nearest segment).

    Each point's distance is computed exactly only to the segments that can be its
    nearest: a segment whose bounding ball lies farther from the point than the segment
    with the nearest ball centre is skipped. The balls' distances come from one matrix
    product, its rounding bounded by a slack; the distances kept are the same floats as
    when every segment is computed (`_segment_distances` on each pair).

    Args:
        points: configurations [rad], (M, D).
        polyline: vertices [rad], (N, D), N >= 1.
        chunk: points per batch of the ball distances (bounds memory to chunk x N).

    Returns:
        Distances [rad], (M,).
    """
    points = np.asarray(points, float)
    polyline = np.asarray(polyline, float)
    if len(polyline) == 1:
        return np.sqrt(_segment_distances(points, polyline, np.zeros_like(polyline)))
    a, d = polyline[:-1], np.diff(polyline, axis=0)
    centre, radius = a + 0.5 * d, 0.5 * np.sqrt(np.einsum("nd,nd->n", d, d))
    centre_sq = np.einsum("nd,nd->n", centre, centre)
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        p = points[i : i + chunk]
        p_sq = np.einsum("md,md->m", p, p)
        ball_sq = p @ centre.T  # squared distance of each point to each ball's centre:
        ball_sq *= -2.0
        ball_sq += p_sq[:, None]
        ball_sq += centre_sq[None]
        # whose rounding is far below `slack`, so a segment whose ball is farther than
        # the point's distance to the segment of the nearest centre cannot be nearer.
        slack = 1e-12 * (p_sq + centre_sq.max() + 1.0)
        nearest = ball_sq.argmin(axis=1)
        upper = np.sqrt(_segment_distances(p, a[nearest], d[nearest])) + 1e-9
        reach = upper[:, None] + radius[None]
        reach *= reach
        reach += slack[:, None]
        rows, segs = np.nonzero(ball_sq <= reach)  # row-major: each row's in order
        sq = _segment_distances(p[rows], a[segs], d[segs])
        starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
        out[i : i + chunk] = np.sqrt(np.minimum.reduceat(sq, starts))
    return out


def _segment_distances(points: np.ndarray, a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Squared distance of each point (K, D) to its segment from a (K, D) along d (K, D)."""
    dd = np.maximum(np.einsum("kd,kd->k", d, d), 1e-300)
    p = points - a
    u = np.clip(np.einsum("kd,kd->k", p, d) / dd, 0.0, 1.0)
    r = p - u[:, None] * d
    return np.einsum("kd,kd->k", r, r)


def densify(q_rad: np.ndarray, max_step_rad: float) -> np.ndarray:
    """Linear interpolation of a joint path so no joint moves more than `max_step_rad` [rad].

    Args:
        q_rad: waypoints [rad], (N, D).
        max_step_rad: largest per-joint step between returned rows [rad].

    Returns:
        Waypoints [rad], (M, D), M >= N, containing every input row.
    """
    q_rad = np.asarray(q_rad, float)
    if len(q_rad) < 2:
        return q_rad[:1].copy()
    step = np.diff(q_rad, axis=0)
    n = np.maximum(1, np.ceil(np.max(np.abs(step), axis=1) / max_step_rad).astype(np.intp))
    seg = np.repeat(np.arange(len(n)), n)
    j = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 1  # 1 .. n per segment
    # As np.linspace(0, 1, n + 1)[1:]: j * (1 / n), the last one exactly 1.
    s = np.where(j == n[seg], 1.0, j * (1.0 / n[seg]))[:, None]
    return np.concatenate([q_rad[:1], q_rad[seg] + s * (q_rad[seg + 1] - q_rad[seg])])
