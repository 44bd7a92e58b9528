"""Tests of the lazily filled distance bounds (services/robot/distance_bound.py)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from services.robot.distance_bound import DistanceBound


def test_bounds_enclose_the_exact_distance():
    """For query points near, among and far outside the points (outside the grid too), the
    lower bound never exceeds the exact nearest distance and the upper bound is never below
    it; below the caller's need the fine grid keeps the lower bound within a cell diagonal
    of the exact distance."""
    rng = np.random.default_rng(5)
    points = rng.uniform([0.3, -0.3, 0.0], [0.7, 0.3, 0.2], (4000, 3))
    tree = cKDTree(points)
    bound = DistanceBound(tree, 0.01, 0.12, 0.04)
    x = np.concatenate(
        [
            points[rng.integers(0, len(points), 3000)] + rng.normal(0.0, 0.02, (3000, 3)),
            rng.uniform([-0.5, -1.0, -0.5], [1.5, 1.0, 1.0], (3000, 3)),
        ]
    )
    exact, _ = tree.query(x, k=1)
    need = 0.1
    lower, upper = bound.bounds(x, need)
    assert np.all(lower <= exact + 1e-12)
    assert np.all(upper >= exact - 1e-12)
    assert np.isfinite(upper).mean() > 0.3
    resolved = exact < need
    assert np.all(lower[resolved] >= exact[resolved] - np.sqrt(3.0) * 0.01 - 1e-12)
    again, _ = bound.bounds(x, need)  # from the filled grids, without the KD-tree
    computed = bound.cells_computed
    np.testing.assert_array_equal(again, lower)
    assert bound.cells_computed == computed
