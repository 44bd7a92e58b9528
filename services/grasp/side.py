"""Side grasps from the robot's side on single-view clouds.

The approach is horizontal, along the direction from the robot base to the object turned by a
few yaws, so it comes in through the faces the camera behind the robot sees. The closing axis
is horizontal too and hand x vertical. At a few heights, a horizontal slab through the object
gives its visible front: its extent across the approach is the width (a cylinder's silhouette,
a box's front face), its nearest point the depth at which the pads start. The pads go
`pad_depth_m` past the front (at most half the width), never so deep that the front reaches
the palm, and only where the object stands taller than the pad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protocol.errors import ConfigError
from services.grasp.candidates import Candidate
from services.grasp.slab import (
    HandReach,
    cut,
    finite_points,
    hand_candidate,
    intervals,
    lowest_z,
    radial_of,
)


@dataclass(frozen=True)
class SideConfig:
    """Sampling and scoring of side grasps."""

    # Approach yaws about the base-to-object direction [deg]. The camera sits behind the base,
    # so its view differs from that direction by ~10 deg on the table; a larger yaw would cut
    # the visible silhouette of a round object short on one side and underestimate its width.
    yaws_deg: tuple[float, ...] = (0.0, 10.0, -10.0)
    height_fractions: tuple[float, ...] = (0.5, 0.3)  # grasp heights, share of visible height
    min_height_m: float = 0.045  # grasp height above the support: palm half 3.2 cm + margin [m]
    top_keep_m: float = 0.012  # pads stay this far below the object's top [m]
    slab_half_m: float = 0.01  # slab half-thickness: pad half length 8.8 mm + 1.2 mm [m]
    run_gap_m: float = 0.03  # narrower gaps cannot take a finger (2.6 cm + margins): one part [m]
    max_shift_m: float = 0.05  # interval midpoints kept this close to the object's axis [m]
    pad_depth_m: float = 0.025  # pad centre past the front, at most half the width [m]
    min_pad_depth_m: float = 0.008  # pads at least this far past the front [m]
    palm_clearance_m: float = 0.006  # the front kept this far from the palm face [m]
    band_margin_m: float = 0.005  # slab points down to the finger tips plus this count [m]
    table_clearance_m: float = 0.006  # swept hand kept this far above the table [m]
    max_width_m: float = 0.072  # 0.08 m opening minus 2 x 4 mm (the validator's hand margin) [m]
    min_width_m: float = 0.004  # narrower intervals are noise [m]
    max_candidates: int = 12  # best-scored side candidates kept per object
    score_scale: float = 0.6  # side scores are scaled below top-down ones (in [0, 1])
    full_margin_m: float = 0.02  # width margin below max_width_m that scores in full [m]

    def __post_init__(self) -> None:
        if not self.yaws_deg or any(abs(y) > 90.0 for y in self.yaws_deg):
            raise ConfigError("yaws_deg must be non-empty and within +-90 deg", got=self.yaws_deg)
        if not self.height_fractions or any(not 0.0 < f < 1.0 for f in self.height_fractions):
            raise ConfigError("height_fractions must lie in (0, 1)", got=self.height_fractions)
        if not 0.0 <= self.min_width_m < self.max_width_m:
            raise ConfigError(
                "need 0 <= min_width_m < max_width_m",
                min_width_m=self.min_width_m,
                max_width_m=self.max_width_m,
            )
        if not 0.0 < self.score_scale <= 1.0:
            raise ConfigError("score_scale must be in (0, 1]", got=self.score_scale)


def side_candidates(
    points_world: np.ndarray,
    *,
    table_z: float,
    reach: HandReach,
    config: SideConfig,
) -> list[Candidate]:
    """Horizontal grasps from the robot's side for one object's (possibly single-view) cloud.

    Args:
        points_world: (N, 3) visible surface points of the object, world frame [m].
        table_z: height of the table top [m].
        reach: pad placement and swept corners of the open hand.
        config: sampling and scoring parameters.

    Returns:
        At most `config.max_candidates` candidates, best score first; deterministic.
    """
    points = finite_points(points_world)
    if len(points) < 3:
        return []
    radial = radial_of(points)
    bottom, top = float(points[:, 2].min()), float(points[:, 2].max())
    axis_xy = points.mean(axis=0)
    max_depth = reach.palm_gap_m - config.palm_clearance_m  # front this far before the pads
    band_depth = max_depth + reach.pad_tip_m + config.band_margin_m
    scored: list[tuple[float, Candidate]] = []
    for frac in config.height_fractions:
        h = max(bottom + frac * (top - bottom), table_z + config.min_height_m)
        if h > top - config.top_keep_m - reach.pad_half_x_m:
            continue
        centre = np.array([axis_xy[0], axis_xy[1], h])
        for yaw in np.deg2rad(config.yaws_deg):
            cy, sy = np.cos(yaw), np.sin(yaw)
            z = np.array([cy * radial[0] - sy * radial[1], sy * radial[0] + cy * radial[1], 0.0])
            y = np.array([-z[1], z[0], 0.0])
            x = np.cross(y, z)  # vertical
            c = cut(points, centre, x, y, z)
            near = (np.abs(c.px) <= config.slab_half_m) & (
                np.abs(c.py) <= config.max_shift_m + 0.5 * config.max_width_m
            )
            if not near.any():
                continue
            front = float(c.pz[near].min())
            band = near & (c.pz <= front + band_depth)
            s, depth = c.py[band], c.pz[band]
            for lo, hi in intervals(s, config.run_gap_m, config.min_width_m, config.max_width_m):
                mid_s = 0.5 * (lo + hi)
                if abs(mid_s) > config.max_shift_m:
                    continue
                local_front = float(depth[(s >= lo) & (s <= hi)].min())
                d = min(config.pad_depth_m, 0.5 * (hi - lo), max_depth)
                if d < config.min_pad_depth_m:
                    continue
                mid = centre + mid_s * y + (local_front + d) * z
                if lowest_z(reach, x, y, z, mid) < table_z + config.table_clearance_m:
                    continue
                width = hi - lo
                score = config.score_scale * (
                    0.5 * (1.0 - min(abs(mid_s) / config.max_shift_m, 1.0))
                    + 0.25 * np.cos(yaw)
                    + 0.25 * min((config.max_width_m - width) / config.full_margin_m, 1.0)
                )
                scored.append((score, hand_candidate(x, y, z, mid, width, score, reach, radial)))
    scored.sort(key=lambda sc: -sc[0])
    return [c for _, c in scored[: config.max_candidates]]
