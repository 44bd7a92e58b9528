"""Joint trajectories as a controller receives them: their definition, limits and checks.

A trajectory is N samples (t_i, q_i) with t_0 = 0 and strictly increasing times. What the
arm follows is the C2 cubic spline through those samples at rest at both ends (scipy's
`CubicSpline` with `bc_type="clamped"`): the planner (`services/motion/timing.py`) makes
its samples from that spline and every executor rebuilds the same one from the samples
(`trajectory_spline`), so the velocity feed-forward is the spline's own derivative and
the jerk is piecewise constant, never an acceleration step.

`check_trajectory` is what an executor (the simulator, a hardware bridge) calls before it
moves anything: finite values, increasing times, the first sample at the measured joints,
and position, velocity, acceleration and jerk of the spline within the Panda's limits
everywhere, not only at the samples (each spline piece is a cubic, so its extremes are
found exactly). A trajectory that breaks any rule raises `TrajectoryRejected` naming the
rule, the joint, the worst value and the limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from protocol.errors import TrajectoryRejected
from services.robot.model import RobotModel

# Franka Panda joint acceleration limits [rad/s^2] (Franka Control Interface datasheet).
PANDA_ACCELERATION_RAD_S2 = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
# Franka Panda joint jerk limits [rad/s^3] (Franka Control Interface datasheet).
PANDA_JERK_RAD_S3 = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of the arm, each (7,).

    Attributes:
        lower_rad: lower position limits [rad].
        upper_rad: upper position limits [rad].
        velocity_rad_s: velocity limits [rad/s].
        acceleration_rad_s2: acceleration limits [rad/s^2].
        jerk_rad_s3: jerk limits [rad/s^3].
    """

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray
    jerk_rad_s3: np.ndarray

    @classmethod
    def panda(cls, robot: RobotModel) -> JointLimits:
        """Position and velocity limits from the URDF, acceleration and jerk from the
        datasheet."""
        return cls(
            lower_rad=np.asarray(robot.lower_rad, float),
            upper_rad=np.asarray(robot.upper_rad, float),
            velocity_rad_s=np.asarray(robot.velocity_limit_rad_s, float),
            acceleration_rad_s2=np.array(PANDA_ACCELERATION_RAD_S2),
            jerk_rad_s3=np.array(PANDA_JERK_RAD_S3),
        )


@dataclass(frozen=True)
class Peaks:
    """Largest |value| per joint of a spline's derivatives over its whole duration, each (7,).

    Attributes:
        velocity_rad_s: [rad/s].
        acceleration_rad_s2: [rad/s^2].
        jerk_rad_s3: [rad/s^3].
    """

    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray
    jerk_rad_s3: np.ndarray


def trajectory_spline(times_s: np.ndarray, q_rad: np.ndarray) -> CubicSpline:
    """The trajectory that the samples define: C2 cubic spline, zero velocity at both ends.

    Args:
        times_s: sample times [s], (N,), N >= 2, strictly increasing.
        q_rad: joint positions [rad], (N, 7).
    """
    return CubicSpline(times_s, q_rad, bc_type="clamped")


def _range_of_pieces(c: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) per joint of the polynomial pieces sum_k c[k] tau^(K-1-k), tau in [0, h].

    Args:
        c: coefficients, highest power first, (K, n, D) with K <= 4 (as scipy's `PPoly.c`).
        h: piece lengths, (n,).
    """
    c = np.concatenate([np.zeros((4 - len(c), *c.shape[1:])), c])  # as a cubic
    a3, a2, a1 = c[0], c[1], c[2]
    taus = [np.zeros_like(a1), np.broadcast_to(h[:, None], a1.shape)]
    # Stationary points: roots of 3 a3 tau^2 + 2 a2 tau + a1 (a line when a3 = 0).
    qa, qb, qc = 3.0 * a3, 2.0 * a2, a1
    disc = qb * qb - 4.0 * qa * qc
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.abs(qa) > 1e-300
        taus.append(np.where(quad, (-qb + sq) / (2.0 * qa), -qc / qb))
        taus.append(np.where(quad, (-qb - sq) / (2.0 * qa), -qc / qb))
    lo, hi = np.full(a1.shape, np.inf), np.full(a1.shape, -np.inf)
    for tau in taus:
        ok = np.isfinite(tau) & (tau >= 0.0) & (tau <= h[:, None])
        tau = np.where(ok, tau, 0.0)
        value = np.where(ok, ((a3 * tau + a2) * tau + a1) * tau + c[3], np.nan)
        lo, hi = np.fmin(lo, value), np.fmax(hi, value)
    return lo.min(axis=0), hi.max(axis=0)


def peaks(spline: CubicSpline) -> Peaks:
    """Exact largest |velocity|, |acceleration| and |jerk| per joint of a cubic spline."""
    h = np.diff(spline.x)
    out = []
    for order in (1, 2, 3):
        d = spline.derivative(order)
        lo, hi = _range_of_pieces(d.c, h)
        out.append(np.maximum(np.abs(lo), np.abs(hi)))
    return Peaks(*out)


def position_range(spline: CubicSpline) -> tuple[np.ndarray, np.ndarray]:
    """Exact (min, max) joint positions [rad] per joint along a cubic spline, each (7,)."""
    return _range_of_pieces(spline.c, np.diff(spline.x))


def _worst(values: np.ndarray, limits: np.ndarray, rule: str, unit: str, segment: int) -> None:
    ratio = values / limits
    j = int(np.argmax(ratio))
    if ratio[j] > 1.0 + 1e-9:
        raise TrajectoryRejected(
            f"{rule} of joint {j + 1} reaches {values[j]:.4g} {unit}, over its limit "
            f"{limits[j]:.4g} {unit}; slow the trajectory down (time scaling by k divides "
            f"velocity by k, acceleration by k^2, jerk by k^3)",
            rule=rule,
            joint=j + 1,
            value=float(values[j]),
            limit=float(limits[j]),
            segment=segment,
        )


# What one execute request may ask for: enough for any pick (a few seconds per motion, a
# few hundred samples), small enough that a wrong or hostile request cannot hold the arm
# (and the sim's worker) for minutes.
MAX_SAMPLES = 10_000  # per segment
MAX_SEGMENT_S = 60.0  # per segment [s]
MAX_SEGMENTS = 16  # per request
MAX_REQUEST_S = 120.0  # all segments of one request [s]


def check_request_size(durations_s: list[float]) -> None:
    """Refuse a request of more than `MAX_SEGMENTS` segments or `MAX_REQUEST_S` in all.

    Args:
        durations_s: each segment's last sample time [s].

    Raises:
        TrajectoryRejected: rule "size" or "duration".
    """
    if len(durations_s) > MAX_SEGMENTS:
        raise TrajectoryRejected(
            f"{len(durations_s)} segments in one request; at most {MAX_SEGMENTS}",
            rule="size", segments=len(durations_s), limit=MAX_SEGMENTS,
        )  # fmt: skip
    total = float(sum(durations_s))
    if not total <= MAX_REQUEST_S:
        raise TrajectoryRejected(
            f"the segments last {total:.1f} s together; at most {MAX_REQUEST_S:.0f} s",
            rule="duration", value=total, limit=MAX_REQUEST_S,
        )  # fmt: skip


def check_trajectory(
    times_s: np.ndarray,
    q_rad: np.ndarray,
    q_measured_rad: np.ndarray,
    limits: JointLimits,
    start_tolerance_rad: float,
    segment: int = 0,
) -> CubicSpline | None:
    """The trajectory's spline if an executor may run it, else `TrajectoryRejected`.

    Args:
        times_s: sample times [s], (N,).
        q_rad: joint samples [rad], (N, 7).
        q_measured_rad: the arm's measured joints where the trajectory starts [rad], (7,).
        limits: the arm's limits (unscaled: the controller's, not the planner's).
        start_tolerance_rad: largest |q_0 - q_measured| per joint accepted [rad].
        segment: index of the trajectory in its request, for the error's evidence.

    Returns:
        The spline to follow, or None for a single sample (hold still, nothing to follow).

    Raises:
        TrajectoryRejected: which rule failed (`rule` in its evidence: "shape", "size",
            "finite", "times", "duration", "start", "position", "velocity", "acceleration"
            or "jerk").
    """
    times = np.asarray(times_s, float)
    q = np.asarray(q_rad, float)
    if times.ndim != 1 or q.shape != (times.size, 7) or times.size == 0:
        raise TrajectoryRejected(
            f"need times_s (N,) and q_rad (N, 7) with N >= 1, got {times.shape} and {q.shape}",
            rule="shape",
            segment=segment,
        )
    if times.size > MAX_SAMPLES:
        raise TrajectoryRejected(
            f"{times.size} samples in one segment; at most {MAX_SAMPLES}",
            rule="size", value=int(times.size), limit=MAX_SAMPLES, segment=segment,
        )  # fmt: skip
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(q))):
        raise TrajectoryRejected(
            "times_s and q_rad must be finite (no NaN or inf)", rule="finite", segment=segment
        )
    if times[0] != 0.0 or np.any(np.diff(times) <= 0.0):
        raise TrajectoryRejected(
            "times_s must start at 0 and increase strictly",
            rule="times",
            first_s=float(times[0]),
            segment=segment,
        )
    if times[-1] > MAX_SEGMENT_S:
        raise TrajectoryRejected(
            f"the segment lasts {times[-1]:.1f} s; at most {MAX_SEGMENT_S:.0f} s",
            rule="duration", value=float(times[-1]), limit=MAX_SEGMENT_S, segment=segment,
        )  # fmt: skip
    gap = np.abs(q[0] - np.asarray(q_measured_rad, float))
    if np.max(gap) > start_tolerance_rad:
        j = int(np.argmax(gap))
        raise TrajectoryRejected(
            f"the first sample is {gap[j]:.4f} rad from the measured joint {j + 1}; "
            f"start the trajectory at the measured joints (within {start_tolerance_rad} rad)",
            rule="start",
            joint=j + 1,
            value=float(gap[j]),
            limit=start_tolerance_rad,
            segment=segment,
        )
    if times.size == 1:
        lo, hi = q[0], q[0]
        spline = None
    else:
        spline = trajectory_spline(times, q)
        lo, hi = position_range(spline)
    below, above = limits.lower_rad - lo, hi - limits.upper_rad
    if max(below.max(), above.max()) > 1e-6:
        j = int(np.argmax(np.maximum(below, above)))
        raise TrajectoryRejected(
            f"joint {j + 1} leaves its range [{limits.lower_rad[j]:.4f}, "
            f"{limits.upper_rad[j]:.4f}] rad: it reaches [{lo[j]:.4f}, {hi[j]:.4f}]",
            rule="position",
            joint=j + 1,
            segment=segment,
        )
    if spline is not None:
        p = peaks(spline)
        _worst(p.velocity_rad_s, limits.velocity_rad_s, "velocity", "rad/s", segment)
        _worst(
            p.acceleration_rad_s2, limits.acceleration_rad_s2, "acceleration", "rad/s^2", segment
        )
        _worst(p.jerk_rad_s3, limits.jerk_rad_s3, "jerk", "rad/s^3", segment)
    return spline
