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
from collections.abc import Sequence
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

    The voxels that may block a grasp of an object are listed once per object; at each pose
    only those whose centres lie in the world-axis box around the hand's union box are put
    in the hand frame and tested against its boxes.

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
        # Per object: the voxels that may block its grasps, (V, 3) indices (as floats) and
        # centres [m], and (V,) their groups.
        self._blocking: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def blockers(self, oid: int, T_world_hand: np.ndarray) -> frozenset[int]:
        """Ids of the objects whose region voxels lie in the hand at `T_world_hand`.

        Args:
            oid: the grasped object; voxels it helps hide are exempt.
            T_world_hand: (4, 4) grasp pose of the `panda_hand` frame [m].

        Returns:
            The union of the occluder sets of the voxels inside the hand or between the
            fingers; empty without a volume.
        """
        return self.blockers_of_poses(oid, [T_world_hand])[0]

    def blockers_of_poses(
        self, oid: int, T_world_hands: Sequence[np.ndarray] | np.ndarray
    ) -> list[frozenset[int]]:
        """`blockers` of each pose in turn, all poses' voxels tested together."""
        regions = self.regions
        n = len(T_world_hands)
        if not regions.sets or n == 0:
            return [frozenset()] * n
        if oid not in self._blocking:  # voxels that may block oid: (V, 3) indices, centres
            ijk = np.argwhere(regions.blocking(oid)[regions.group_grid])
            group = regions.group_grid[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
            centres = regions.origin_m + (ijk + 0.5) * regions.voxel_m
            self._blocking[oid] = (ijk.astype(float), centres, group)
        voxels, centres, group = self._blocking[oid]
        T = np.asarray(T_world_hands, float).reshape(n, 4, 4)
        R, t = T[:, :3, :3], T[:, :3, 3]
        corners = self._corners @ R.transpose(0, 2, 1) + t[:, None]  # (n, 8, 3) world [m]
        first = np.ceil((corners.min(axis=1) - regions.origin_m) / regions.voxel_m - 0.5)
        last = np.floor((corners.max(axis=1) - regions.origin_m) / regions.voxel_m - 0.5)
        # Voxels in some pose's box first, then (pose, voxel) pairs in that pose's box.
        some = ((voxels >= first.min(axis=0)) & (voxels <= last.max(axis=0))).all(axis=1)
        voxels, centres, group = voxels[some], centres[some], group[some]
        in_box = np.ones((n, len(voxels)), bool)
        for axis in range(3):
            index = voxels[:, axis]
            in_box &= (index >= first[:, axis, None]) & (index <= last[:, axis, None])
        pose, row = np.nonzero(in_box)  # by pose, then voxel
        if len(pose) == 0:
            return [frozenset()] * n
        ends = np.cumsum(in_box.sum(axis=1)).tolist()
        local = np.concatenate(  # (M, 3) voxel centres in the hand frame of their pose [m]
            [
                (centres[row[begin:end]] - t[k]) @ R[k]
                for k, (begin, end) in enumerate(zip([0, *ends[:-1]], ends, strict=True))
            ]
        )
        _, in_gap, in_body = self.hand.classify(np.ascontiguousarray(local.T))
        hit = in_gap | in_body
        stride = len(regions.sets)
        pairs = np.unique(pose[hit] * stride + group[row[hit]])  # (pose, group), by pose
        starts = np.searchsorted(pairs, np.arange(n + 1) * stride)
        return [
            frozenset().union(*(regions.sets[g % stride] for g in pairs[starts[k] : starts[k + 1]]))
            for k in range(n)
        ]
