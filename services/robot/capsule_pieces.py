"""Capsules against obstacle points: settled by distance bounds, measured where they cannot.

Each capsule axis is cut into equal pieces. For an obstacle point p and a piece of half
length h, the closest axis point is a piece end (distance >= the bound there) or the foot
of a perpendicular within h of an end (distance^2 >= bound^2 - h^2). So with R = radius +
margin, a piece is clear when the lower bound at both its ends is at least sqrt(R^2 + h^2),
and the capsule is hit when the upper bound at any axis sample is below R. Only pieces of
configurations that neither settles are measured exactly, against the points near them.
"""

from __future__ import annotations

import numpy as np

from services.robot.distance_bound import DistanceBound
from services.robot.segments import segment_point_gaps

_SAFETY_M = 1e-9  # a bound must beat a threshold by this much: rounding never decides


class CapsulePieces:
    """The piece layout of K capsules and the clearance test built on it.

    Args:
        length_m: axis lengths [m], (K,).
        radius_m: radii [m], (K,).
        max_piece_m: longest piece [m]; a piece is also at most one radius long, so that
            sqrt(R^2 + h^2) asks at most 12 % of the radius more than R.
    """

    def __init__(self, length_m: np.ndarray, radius_m: np.ndarray, max_piece_m: float) -> None:
        piece_m = np.minimum(max_piece_m, radius_m)
        count = np.maximum(1, np.ceil(length_m / piece_m - 1e-9).astype(np.intp))
        start = np.concatenate([[0], np.cumsum(count + 1)[:-1]])
        self.radius_m = radius_m
        self.sample_capsule = np.repeat(np.arange(len(count)), count + 1)
        self.sample_fraction = np.concatenate([np.linspace(0.0, 1.0, n + 1) for n in count])
        pieces = [s + np.arange(n) for s, n in zip(start, count, strict=True)]
        self.piece_lo = np.concatenate(pieces)
        self.piece_capsule = self.sample_capsule[self.piece_lo]
        self.half_m = 0.5 * length_m / count

    def clear(
        self, bound: DistanceBound, a: np.ndarray, b: np.ndarray, keep: np.ndarray, margin_m: float
    ) -> np.ndarray:
        """(N,) whether every kept capsule a -> b (N, K, 3) keeps `margin_m` [m] from the
        bound's points; `keep` (K,) marks the capsules tested."""
        cap = self.sample_capsule
        samples = a[:, cap] + self.sample_fraction[:, None] * (b - a)[:, cap]
        reach = self.radius_m + margin_m
        clear_at = np.where(keep, np.sqrt(reach**2 + self.half_m**2) + _SAFETY_M, -np.inf)
        lower, upper = bound.bounds(samples, clear_at[cap])
        ok = ~np.any(keep[cap] & (upper < reach[cap] - _SAFETY_M), axis=1)
        short = (lower < clear_at[cap]) & ok[:, None]
        lo = self.piece_lo
        rows, pieces = np.nonzero(short[:, lo] | short[:, lo + 1])
        if len(rows):
            radius = self.radius_m[self.piece_capsule[pieces]]
            start, end = samples[rows, lo[pieces]], samples[rows, lo[pieces] + 1]
            gaps, owner = segment_point_gaps(bound.tree, start, end, radius, margin_m)
            ok[rows[owner[gaps < margin_m]]] = False
        return ok
