"""Time parameterisation of joint paths under velocity and acceleration limits.

The path is densified so no joint moves more than `waypoint_step_rad` between
waypoints, then timed along its joint-space arc length s with a forward/backward pass
(the discrete form of time-optimal path parameterisation for a piecewise linear path):
each segment has a constant path acceleration within the joint acceleration limits, each
waypoint's path speed respects the joint velocity limits of both segments it joins, and
at a corner the speed is low enough that the joint velocities jump by at most
`corner_jump_rad_s`. Linear interpolation between the returned waypoints (e.g. at 500 Hz)
never exceeds the velocity limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.errors import ConfigError, InvalidRequest

# Franka Panda joint acceleration limits [rad/s^2] (Franka Control Interface datasheet).
PANDA_ACCELERATION_RAD_S2 = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)


@dataclass(frozen=True)
class TimingConfig:
    """Limits of the time parameterisation.

    Attributes:
        velocity_scale: fraction of the URDF velocity limits used (0, 1].
        acceleration_scale: fraction of the datasheet acceleration limits used (0, 1].
        acceleration_rad_s2: per-joint acceleration limits before scaling [rad/s^2].
        waypoint_step_rad: largest per-joint change between waypoints [rad].
        corner_jump_rad_s: largest per-joint velocity jump allowed at a path corner [rad/s].
    """

    velocity_scale: float = 0.5
    acceleration_scale: float = 0.3
    acceleration_rad_s2: tuple[float, ...] = PANDA_ACCELERATION_RAD_S2
    waypoint_step_rad: float = 0.05
    corner_jump_rad_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("velocity_scale", "acceleration_scale"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ConfigError(f"{name} must be in (0, 1]", field=name, value=value)
        for name in ("waypoint_step_rad", "corner_jump_rad_s"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0", field=name, value=getattr(self, name))
        if len(self.acceleration_rad_s2) != 7 or min(self.acceleration_rad_s2) <= 0.0:
            raise ConfigError("acceleration_rad_s2 needs 7 positive values")


@dataclass(frozen=True)
class TimedPath:
    """A joint trajectory for linear interpolation.

    Attributes:
        times_s: waypoint times from 0 [s], (N,), strictly increasing.
        q_rad: waypoints [rad], (N, 7).
    """

    times_s: np.ndarray
    q_rad: np.ndarray

    @property
    def duration_s(self) -> float:
        """Time of the last waypoint [s]."""
        return float(self.times_s[-1])


def time_parameterize(
    q_rad: np.ndarray, velocity_limit_rad_s: np.ndarray, config: TimingConfig
) -> TimedPath:
    """Waypoint times for `q_rad` that start and end at rest within the scaled limits.

    Args:
        q_rad: joint path [rad], (N, 7), N >= 1.
        velocity_limit_rad_s: unscaled per-joint velocity limits [rad/s], (7,).
        config: scaling and spacing.

    Returns:
        The densified path with its times; a single waypoint when the path does not move.
    """
    q_rad = np.asarray(q_rad, float)
    if q_rad.ndim != 2 or q_rad.shape[0] < 1 or not np.all(np.isfinite(q_rad)):
        raise InvalidRequest("q_rad must be a finite (N, D) array with N >= 1", shape=q_rad.shape)
    v_max = config.velocity_scale * np.asarray(velocity_limit_rad_s, float)
    a_max = config.acceleration_scale * np.asarray(config.acceleration_rad_s2, float)
    if v_max.shape != (q_rad.shape[1],):
        raise InvalidRequest("one velocity limit per joint", joints=q_rad.shape[1])
    q = densify(q_rad, config.waypoint_step_rad)
    moved = np.concatenate([[True], np.linalg.norm(np.diff(q, axis=0), axis=1) > 1e-9])
    q = q[moved]
    if len(q) == 1:
        return TimedPath(np.zeros(1), q)

    dq = np.diff(q, axis=0)
    ds = np.linalg.norm(dq, axis=1)  # arc length per segment [rad]
    u = np.abs(dq / ds[:, None])  # |dq/ds| per joint
    with np.errstate(divide="ignore"):
        seg_speed = np.min(v_max / u, axis=1)  # largest ds/dt per segment
        seg_accel = np.min(a_max / u, axis=1)  # largest |d2s/dt2| per segment
        jump = np.max(np.abs(np.diff(dq / ds[:, None], axis=0)), axis=1)
        corner = np.where(jump > 1e-12, config.corner_jump_rad_s / jump, np.inf)

    speed = np.zeros(len(q))
    speed[1:-1] = np.minimum(np.minimum(seg_speed[:-1], seg_speed[1:]), corner)
    for i in range(len(ds)):  # forward: reachable from the start
        speed[i + 1] = min(speed[i + 1], np.sqrt(speed[i] ** 2 + 2 * seg_accel[i] * ds[i]))
    for i in range(len(ds) - 1, -1, -1):  # backward: able to stop at the end
        speed[i] = min(speed[i], np.sqrt(speed[i + 1] ** 2 + 2 * seg_accel[i] * ds[i]))

    mean_speed = 0.5 * (speed[:-1] + speed[1:])
    # A segment that starts and ends at rest (a one-segment path) is a bang-bang move.
    rest_to_rest = 2.0 * np.sqrt(ds / seg_accel)
    with np.errstate(divide="ignore"):
        dt = np.where(mean_speed > 1e-9, ds / np.maximum(mean_speed, 1e-12), rest_to_rest)
    dt = np.maximum(dt, ds / seg_speed)
    return TimedPath(np.concatenate([[0.0], np.cumsum(dt)]), q)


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
