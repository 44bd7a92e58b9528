"""A grasped object as small spheres that move with the hand, tested against obstacle points.

The object's points (in the `panda_hand` frame) are grouped into clusters of nearby points,
each with a bounding radius. A cluster whose centre is farther from every obstacle point,
by the distance bound, than its radius plus the clearance needs no further look; the points
of the other clusters are bounded one by one, and those still undecided are measured with
the KD-tree, as the exact test does for all of them.
"""

from __future__ import annotations

import numpy as np

from services.robot.distance_bound import DistanceBound

_SAFETY_M = 1e-9  # a bound must beat a threshold by this much: rounding never decides


class AttachedClusters:
    """The points of a grasped object grouped by a grid in the hand frame.

    Args:
        points_hand_m: the object's points in the `panda_hand` frame [m], (M, 3).
        cluster_m: grid cell edge of the grouping [m].
    """

    def __init__(self, points_hand_m: np.ndarray, cluster_m: float) -> None:
        keys = np.floor(points_hand_m / cluster_m).astype(np.int64)
        _, label = np.unique(keys, axis=0, return_inverse=True)
        label = label.reshape(-1)
        order = np.argsort(label, kind="stable")
        self.points_m = points_hand_m[order]
        label = label[order]
        count = np.bincount(label)
        self.start = np.concatenate([[0], np.cumsum(count)[:-1]])
        self.count = count
        self.centre_m = np.add.reduceat(self.points_m, self.start, axis=0) / count[:, None]
        spread = np.linalg.norm(self.points_m - self.centre_m[label], axis=1)
        self.radius_m = np.maximum.reduceat(spread, self.start)

    def clear(self, bound: DistanceBound, T_world_hand: np.ndarray, reach_m: float) -> np.ndarray:
        """(N,) whether no obstacle point lies within `reach_m` [m] of any object point, for
        each hand pose T_world_hand (N, 4, 4)."""
        rot, trans = T_world_hand[:, :3, :3], T_world_hand[:, :3, 3]
        centres = np.einsum("nij,cj->nci", rot, self.centre_m) + trans[:, None, :]
        need = self.radius_m + reach_m + _SAFETY_M
        lower, _ = bound.bounds(centres, need)
        rows, clusters = np.nonzero(lower < need)
        ok = np.ones(len(T_world_hand), bool)
        if len(rows) == 0:
            return ok
        # Every point of each undecided cluster, with the pose it is seen at.
        n = self.count[clusters]
        owner = np.repeat(rows, n)
        index = np.repeat(self.start[clusters] - np.cumsum(n) + n, n) + np.arange(n.sum())
        points = np.einsum("kij,kj->ki", rot[owner], self.points_m[index]) + trans[owner]
        lower, upper = bound.bounds(points, reach_m + _SAFETY_M)
        ok[owner[upper < reach_m - _SAFETY_M]] = False
        near = (lower <= reach_m + _SAFETY_M) & ok[owner]
        if near.any():
            dist, _ = bound.tree.query(points[near], k=1, distance_upper_bound=reach_m)
            ok[owner[near][np.isfinite(dist)]] = False
        return ok
