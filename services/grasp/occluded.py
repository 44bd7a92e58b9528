"""Occlusion regions as grasp obstacles: occluded voxels grouped by the objects hiding them.

The paper's validated grasps keep the hand out of other objects' occlusion regions, while
"contact with the assigned occlusion volume is permitted" for the grasped object. Here a
voxel blocks a grasp of object `g` when its occluder set is not empty and does not contain
`g`; each id of the set is then a blocker. Two kinds of voxels never block:

- a voxel whose set contains `g` (perhaps with others): it may be `g`'s own hidden back,
  which the fingers close around;
- a voxel with the empty set, hidden only by the background (table, bin): no object to
  remove would uncover it, so it is no object's region.

Voxels are grouped by their occluder set (one group per non-empty row of
`OcclusionVolume.occluder_sets`); a voxel in the hand names its group's ids.

The hand test (rule 4) uses the same inflated, swept box model as the point test of
`validate.py` (`HandModel.classify`: palm, fingers and the gap between them), every box
grown by half the voxel edge `h` on every side: a voxel is caught as soon as its inscribed
ball (radius `h` about its centre) meets a box. The lattice planes of the voxel centres
are at most `2 h` apart along any direction, so a finger of any thickness crossing an
occluded region always has a centre within `h` of its mid-plane: no finger slips between
1 cm centres unnoticed. A box that only clips a corner of an isolated voxel, staying more
than `h` from its centre (a corner is `h * sqrt(3)` from it), can be missed; that is below
the grid's own resolution.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from protocol.messages.volume import OCCLUDED, OcclusionVolume
from services.grasp.hand import HandModel


@dataclass(frozen=True)
class OccludedRegions:
    """The occluded voxels of a scene, grouped by non-empty occluder set, world frame.

    Attributes:
        voxel_m: voxel edge [m]; 0 when there is no volume.
        origin_m: (3,) world corner of voxel (0, 0, 0) [m].
        sets: the occluder set of each group, object ids.
        centres_m: (n_i, 3) voxel centres of each group [m].
        group_grid: (nx, ny, nz) group index of every voxel, -1 where the voxel is not
            occluded or hidden only by the background.
    """

    voxel_m: float
    origin_m: np.ndarray
    sets: tuple[frozenset[int], ...]
    centres_m: tuple[np.ndarray, ...]
    group_grid: np.ndarray

    @classmethod
    def none(cls) -> OccludedRegions:
        """No occlusion volume: no region blocks anything."""
        return cls(0.0, np.zeros(3), (), (), np.full((1, 1, 1), -1, np.int32))

    @classmethod
    def of(cls, volume: OcclusionVolume | None) -> OccludedRegions:
        """Group the occluded voxels of `volume` by set, dropping the empty set (None: none)."""
        if volume is None:
            return cls.none()
        centres, rows = volume.occluded_voxels()
        flat = np.flatnonzero(volume.dense_states().reshape(-1) == OCCLUDED)
        group_of_row = np.full(len(volume.occluder_sets) + 1, -1, np.int32)
        sets: list[frozenset[int]] = []
        groups: list[np.ndarray] = []
        for row, ids in enumerate(volume.occluder_sets):
            members = centres[rows == row]
            if ids and len(members):
                group_of_row[row] = len(sets)
                sets.append(frozenset(int(i) for i in ids))
                groups.append(members)
        grid = np.full(int(np.prod(volume.shape)), -1, np.int32)
        grid[flat] = group_of_row[rows]
        return cls(
            float(volume.voxel_m),
            np.asarray(volume.origin_m, float),
            tuple(sets),
            tuple(groups),
            grid.reshape(volume.shape),
        )

    def blocking(self, oid: int) -> np.ndarray:
        """(G + 1,) whether each group may block a grasp of `oid` (it does not hide `oid`);
        the last entry, False, is what group index -1 looks up."""
        return np.array([oid not in ids for ids in self.sets] + [False], bool)


class OcclusionRule:
    """Rule 4: the inflated, swept hand must hold no voxel of another object's region.

    Only the voxels whose centres lie in the world-axis box around the hand's union box are
    looked up in `group_grid` and tested, so the cost does not grow with the regions.

    Args:
        hand: the validator's hand model (margin and sweep as for surface points).
        regions: the scene's occluded voxels by set.
    """

    def __init__(self, hand: HandModel, regions: OccludedRegions) -> None:
        h = 0.5 * regions.voxel_m
        self.regions = regions
        self.hand = dataclasses.replace(
            hand,
            margin_m=hand.margin_m + h,
            gap_lo_m=hand.gap_lo_m - h,
            gap_hi_m=hand.gap_hi_m + h,
        )
        lo, hi = self.hand.swept_boxes()
        lo = np.minimum(lo.min(axis=0) - self.hand.margin_m, self.hand.gap_lo_m)
        hi = np.maximum(hi.max(axis=0) + self.hand.margin_m, self.hand.gap_hi_m)
        self._corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T
        self._blocking: dict[int, np.ndarray] = {}

    def blockers(self, oid: int, T_world_hand: np.ndarray) -> frozenset[int]:
        """Ids of the objects whose region voxels lie in the hand at `T_world_hand`.

        Args:
            oid: the grasped object; voxels it helps hide are exempt.
            T_world_hand: (4, 4) grasp pose of the `panda_hand` frame [m].

        Returns:
            The union of the occluder sets of the voxels inside the hand or between the
            fingers; empty without a volume.
        """
        regions = self.regions
        if not regions.sets:
            return frozenset()
        R, t = T_world_hand[:3, :3], T_world_hand[:3, 3]
        corners = self._corners @ R.T + t
        shape = np.array(regions.group_grid.shape)
        first = np.ceil((corners.min(axis=0) - regions.origin_m) / regions.voxel_m - 0.5)
        last = np.floor((corners.max(axis=0) - regions.origin_m) / regions.voxel_m - 0.5)
        first, last = np.maximum(first, 0).astype(int), np.minimum(last, shape - 1).astype(int)
        if np.any(last < first):
            return frozenset()
        if oid not in self._blocking:  # (nx, ny, nz): voxels that may block a grasp of oid
            self._blocking[oid] = regions.blocking(oid)[regions.group_grid]
        box = self._blocking[oid][
            first[0] : last[0] + 1, first[1] : last[1] + 1, first[2] : last[2] + 1
        ]
        ijk = np.argwhere(box) + first
        if len(ijk) == 0:
            return frozenset()
        centres_t = (regions.origin_m + (ijk + 0.5) * regions.voxel_m).T
        _, in_gap, in_body = self.hand.classify(R.T @ (centres_t - t[:, None]))
        hit = ijk[in_gap | in_body]
        groups = np.unique(regions.group_grid[hit[:, 0], hit[:, 1], hit[:, 2]])
        return frozenset().union(*(regions.sets[g] for g in groups))
