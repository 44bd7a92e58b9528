"""Top-down (and tilted) footprint grasps on single-view clouds.

The approach points down, tilted up to `max_tilt_deg` about the closing axis toward or away
from the robot. Grasp centres are the centroid of the object's top region, a few points along
its longer horizontal axis, and, through `slab.intervals`, the walls of hollow tops (a mug's
rim). For every centre, closing-axis yaw and tilt, the object's points in a slab spanned by
the closing axis and the approach, down to the finger tips, give the occupied intervals along
the closing axis. Each one narrower than the opening minus a margin, whose visible contour is
square to the closing axis at both ends (2-D antipodal, `slab.contour_quality`), is a
candidate whose pads sit `pad_depth_m` below the local top, pulled up as far as needed to
keep the finger tips above the table.

Whether the fingers fit beside the object (its visible points outside the closing region)
and beside its neighbours is left to the validator.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from protocol.errors import ConfigError
from services.grasp.candidates import Candidate
from services.grasp.slab import (
    HandReach,
    SlabCut,
    contour_quality,
    finite_points,
    hand_candidate,
    intervals,
    lowest_z,
    radial_of,
)


@dataclass(frozen=True)
class FootprintConfig:
    """Sampling and scoring of top-down footprint grasps."""

    yaw_step_deg: float = 15.0  # closing-axis yaws sampled over [0, 180) [deg]
    tilts_deg: tuple[float, ...] = (0.0, 15.0, -15.0, 30.0, -30.0)  # approach tilts [deg]
    top_band_m: float = 0.008  # points this far below the highest form the top: 2 voxels [m]
    long_extent_m: float = 0.07  # top regions longer than this get off-centre grasps [m]
    end_keep_m: float = 0.025  # off-centre grasp centres stay this far from the ends [m]
    slab_half_m: float = 0.01  # slab half-thickness: pad half length 8.8 mm + 1.2 mm [m]
    run_gap_m: float = 0.03  # narrower gaps cannot take a finger (2.6 cm + margins): one part [m]
    max_shift_m: float = 0.05  # interval midpoints kept this close to the grasp centre [m]
    pad_depth_m: float = 0.025  # pad centre below the local top: 2-3 cm gives good contact [m]
    min_pad_depth_m: float = 0.008  # pads at least this far below the top, or no contact [m]
    band_margin_m: float = 0.005  # slab points down to the finger tips plus this count [m]
    table_clearance_m: float = 0.006  # swept hand kept this far above the table [m]
    max_width_m: float = 0.072  # 0.08 m opening minus 2 x 4 mm (the validator's hand margin) [m]
    min_width_m: float = 0.004  # narrower intervals are noise [m]
    max_candidates: int = 48  # best-scored footprint candidates kept per object
    side_offset_m: float = 0.014  # side slabs for the contour slope: slab half + 4 mm [m]
    side_half_m: float = 0.004  # side slab half-thickness: one 4 mm voxel row each side [m]
    contour_cone_deg: float = 20.0  # contour normal within this of the closing axis [deg]
    w_top_down: float = 1.0  # score weight: approach along gravity
    w_antipodal: float = 1.0  # score weight: contour square to the closing axis
    w_centred: float = 0.5  # score weight: grasp centre close to the top-region centroid
    w_margin: float = 0.5  # score weight: width well below the opening
    full_margin_m: float = 0.02  # width margin below max_width_m that scores in full [m]

    def __post_init__(self) -> None:
        if not 0.0 < self.yaw_step_deg <= 90.0:
            raise ConfigError("yaw_step_deg must be in (0, 90]", got=self.yaw_step_deg)
        if any(abs(t) >= 80.0 for t in self.tilts_deg) or not self.tilts_deg:
            raise ConfigError("tilts_deg must be non-empty and within +-80 deg", got=self.tilts_deg)
        if not 0.0 <= self.min_width_m < self.max_width_m:
            raise ConfigError(
                "need 0 <= min_width_m < max_width_m",
                min_width_m=self.min_width_m,
                max_width_m=self.max_width_m,
            )
        if not 0.0 < self.min_pad_depth_m <= self.pad_depth_m:
            raise ConfigError(
                "need 0 < min_pad_depth_m <= pad_depth_m",
                min_pad_depth_m=self.min_pad_depth_m,
                pad_depth_m=self.pad_depth_m,
            )


def _top_centres(points: np.ndarray, config: FootprintConfig) -> tuple[np.ndarray, float]:
    """(C, 3) grasp centres on the top region and its horizontal radius [m]."""
    top = points[points[:, 2] >= points[:, 2].max() - config.top_band_m]
    c = top.mean(axis=0)
    xy = top[:, :2] - c[:2]
    radius = max(float(np.percentile(np.linalg.norm(xy, axis=1), 90)), 1e-3)
    centres = [c]
    if len(top) >= 3:
        _, _, vt = np.linalg.svd(xy, full_matrices=False)
        long_axis = np.array([vt[0, 0], vt[0, 1], 0.0])
        along = xy @ vt[0]
        extent = float(along.max() - along.min())
        if extent > config.long_extent_m:
            shift = 0.5 * extent - config.end_keep_m
            centres += [c + shift * long_axis, c - shift * long_axis]
    return np.array(centres), radius


@functools.cache
def _axes(yaw: float, tilt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand x, y (closing) and z (approach) for a closing-axis yaw and a tilt about it.

    The same few yaws and tilts recur for every object, so the (read-only) axes are cached.
    """
    y = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    side = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # y cross (0, 0, -1)
    z = np.cos(tilt) * np.array([0.0, 0.0, -1.0]) + np.sin(tilt) * side
    axes = (np.cross(y, z), y, z)
    for axis in axes:
        axis.setflags(write=False)
    return axes


def footprint_candidates(
    points_world: np.ndarray,
    *,
    table_z: float,
    reach: HandReach,
    config: FootprintConfig,
) -> list[Candidate]:
    """Top-down and tilted grasps for one object's (possibly single-view) cloud.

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
    centres, radius = _top_centres(points, config)
    radial = radial_of(points)
    yaws = np.deg2rad(np.arange(0.0, 180.0, config.yaw_step_deg))
    band_depth = config.pad_depth_m + reach.pad_tip_m + config.band_margin_m
    cos_cone = np.cos(np.deg2rad(config.contour_cone_deg))
    rows: list[tuple[float, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for centre in centres:
        rel = points - centre  # `cut` about this centre, shared by all its axes
        for tilt in np.deg2rad(config.tilts_deg):
            for yaw in yaws:
                x, y, z = _axes(float(yaw), float(tilt))
                c = SlabCut(rel @ x, rel @ y, rel @ z)
                near = (np.abs(c.px) <= config.slab_half_m) & (
                    np.abs(c.py) <= config.max_shift_m + 0.5 * config.max_width_m
                )
                if not near.any():
                    continue
                front = float(c.pz[near].min())
                deep = c.pz <= front + band_depth
                band = near & deep
                s, depth = c.py[band], c.pz[band]
                found = intervals(s, config.run_gap_m, config.min_width_m, config.max_width_m)
                for lo, hi in found:
                    mid_s = 0.5 * (lo + hi)
                    if abs(mid_s) > config.max_shift_m:
                        continue
                    quality = contour_quality(
                        c.py[deep], c.px[deep], lo, hi, config.side_offset_m, config.side_half_m
                    )
                    if quality < cos_cone:
                        continue
                    inside = (s >= lo) & (s <= hi)
                    local_front = float(depth[inside].min())
                    d = local_front + config.pad_depth_m
                    mid = centre + mid_s * y + d * z
                    # Pull the pads back up the approach until the tips clear the table.
                    short = table_z + config.table_clearance_m - lowest_z(reach, x, y, z, mid)
                    if short > 0.0:
                        d -= short / max(-z[2], 1e-6)
                        mid = centre + mid_s * y + d * z
                    if d < local_front + config.min_pad_depth_m:
                        continue
                    rows.append((quality, hi - lo, mid, x, y, z))
    if not rows:
        return []
    weights = config.w_top_down + config.w_antipodal + config.w_centred + config.w_margin
    scored: list[tuple[float, Candidate]] = []
    for quality, width, mid, x, y, z in rows:
        off = np.linalg.norm((mid - centres[0])[:2])
        score = (
            config.w_top_down * max(-z[2], 0.0)
            + config.w_antipodal * (quality - cos_cone) / (1.0 - cos_cone)
            + config.w_centred * (1.0 - min(float(off / radius), 1.0))
            + config.w_margin * min((config.max_width_m - width) / config.full_margin_m, 1.0)
        ) / weights
        scored.append((score, hand_candidate(x, y, z, mid, width, score, reach, radial)))
    scored.sort(key=lambda sc: -sc[0])
    return [c for _, c in scored[: config.max_candidates]]
