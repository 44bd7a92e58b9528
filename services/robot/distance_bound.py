"""Bounds of the distance to a point set, from lazily filled grids of exact distances.

Planning queries ask "is any obstacle point within R of x?" tens of thousands of times. A
full distance transform of the scene costs ~0.1 s per obstacle set at 1 cm, more than a
whole query. Instead the grid starts empty: the first time a cell is needed, the exact
distance from its centre to the nearest point is taken from the point set's cKDTree (capped
at `reach_m`) and kept. The arm sweeps the same few thousand cells again and again, so the
KD-tree work stays small; a coarse grid settles the points far from everything, so the fine
one is filled only near the obstacles.

The bounds are conservative by construction: the distance to a point set is 1-Lipschitz,
so for any x and the centre c of its cell, d(c) - |x - c| <= d(x) <= d(c) + |x - c|.
Outside the grid (the points' bounding box padded by `reach_m` plus a cell diagonal) x is
first projected onto the grid box, which only brings it closer to every point (there the
upper bound is unknown: nothing is that close).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


class DistanceBound:
    """Lower and upper bounds of the distance [m] from query points to the points of `tree`.

    Two grids: a coarse one answers the query points far from every point, and the fine
    one is read only where the coarse lower bound falls short of what the caller needs.

    Args:
        tree: the obstacle points [m].
        cell_m: fine cell edge [m]; its lower bound is at most a cell diagonal below the
            exact distance (twice the distance to the nearest cell centre).
        reach_m: the fine grid resolves distances up to this value [m]: a lower bound
            certifies no more.
        coarse_cell_m: coarse cell edge [m].
    """

    def __init__(self, tree: cKDTree, cell_m: float, reach_m: float, coarse_cell_m: float) -> None:
        if not 0.0 < cell_m <= coarse_cell_m or reach_m <= 0.0:
            raise ValueError(
                "need 0 < cell_m <= coarse_cell_m and reach_m > 0",
                cell_m,
                coarse_cell_m,
                reach_m,
            )
        self.tree = tree
        self._fine = _Grid(tree, cell_m, reach_m)
        self._coarse = _Grid(tree, coarse_cell_m, reach_m + np.sqrt(3.0) * coarse_cell_m)

    @property
    def cells_computed(self) -> int:
        """Grid cells whose distance the KD-tree has been asked for so far."""
        return self._fine.cells_computed + self._coarse.cells_computed

    def bounds(self, x: np.ndarray, need_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds [m] of the distance from each `x` (..., 3) to the points.

        Args:
            x: query points [m], (..., 3).
            need_m: the distance [m] the caller wants certified, per point (broadcast to
                x's leading shape); the fine grid is read only where the coarse lower bound
                is below it.

        Returns:
            Lower bounds (...) and upper bounds (...) [m]; an upper bound is inf where the
            nearest point is beyond the search.
        """
        lower, upper = self._coarse.bounds(x)
        refine = lower < need_m
        if refine.any():
            fine_lower, fine_upper = self._fine.bounds(x[refine])
            lower[refine] = np.maximum(lower[refine], fine_lower)
            upper[refine] = np.minimum(upper[refine], fine_upper)
        return lower, upper


class _Grid:
    """One lazily filled grid of exact (capped) distances at the cell centres."""

    def __init__(self, tree: cKDTree, cell_m: float, reach_m: float) -> None:
        self.tree = tree
        self.cell_m = cell_m
        # A cell centre is at most a half diagonal from any point of its cell.
        self._cap_m = reach_m + 0.5 * np.sqrt(3.0) * cell_m
        pad = reach_m + np.sqrt(3.0) * cell_m
        self._lo = tree.mins - pad  # the points' bounding box, kept by the tree
        self._shape = np.ceil((tree.maxes + pad - self._lo) / cell_m).astype(np.intp) + 1
        self._hi = self._lo + (self._shape - 1) * cell_m
        self._strides = np.array([self._shape[1] * self._shape[2], self._shape[2], 1])
        # 1 + distance of each cell centre [m]; -1 = farther than the search, 0 = not
        # computed yet (np.zeros is calloc: an untouched grid costs nothing).
        self._memo = np.zeros(int(np.prod(self._shape)))
        self.cells_computed = 0

    def bounds(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper distance bounds [m] of each `x` (..., 3), from its cell centre c:
        d(c) -/+ |x - c|; the upper bound is inf where d(c) is beyond the search."""
        x = np.minimum(np.maximum(x, self._lo), self._hi)  # onto the grid box: closer to all
        cell = ((x - self._lo) * (1.0 / self.cell_m) + 0.5).astype(np.intp)  # nearest node
        flat = cell @ self._strides
        stored = self._memo[flat]
        unknown = stored == 0.0
        if unknown.any():
            self._fill(np.unique(flat[unknown]))
            stored = self._memo[flat]
        centre = self._lo + cell * self.cell_m
        offset = np.sqrt(np.einsum("...i,...i->...", x - centre, x - centre))
        beyond = stored < 0.0
        dist = np.where(beyond, self._cap_m, stored - 1.0)
        return dist - offset, np.where(beyond, np.inf, dist + offset)

    def _fill(self, flat: np.ndarray) -> None:
        """Exact distances of the cell centres `flat` (or "beyond") into the memo."""
        cell = np.stack(np.unravel_index(flat, tuple(self._shape)), axis=-1)
        centres = self._lo + cell * self.cell_m
        dist, _ = self.tree.query(centres, k=1, distance_upper_bound=self._cap_m)
        self._memo[flat] = np.where(np.isfinite(dist), 1.0 + dist, -1.0)
        self.cells_computed += len(flat)
