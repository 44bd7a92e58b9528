"""The hand-only checks of grasp validation, run on many poses of one object at once.

Rules 1-4 of `validate.py` need no IK: the swept hand's corners above the table (rule 1);
no own point in the inflated, swept palm and finger boxes (self collision), enough own points
between the fingers (else empty) and other objects' points there or in the boxes naming
blockers (rules 2 and 3); other objects' occlusion regions in the hand naming blockers too
(rule 4, `occluded.py`). The hand's boxes are the same for every pose, so once each pose has
put its nearby points into the hand frame, the box tests and counts run over the points of
all poses together: the cost per pose is a few array operations, not a few dozen.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from services.grasp.hand import HandModel
from services.grasp.occluded import OcclusionRule

HandStatus = Literal["valid", "blocked", "table_collision", "self_collision", "empty"]


class HandCheck:
    """Hand vs table, surface points and occlusion regions for poses of the `panda_hand` frame.

    Args:
        hand: the validator's hand model (inflated and swept).
        points_by_id: surface points of every object, world frame [m], keyed by object id.
        table_z: table top height [m].
        table_margin_m: swept hand corners kept this far above the table [m].
        min_points_between_pads: own points required between the fingers.
        occlusion: rule 4 on the scene's occlusion regions.
    """

    def __init__(
        self,
        hand: HandModel,
        points_by_id: dict[int, np.ndarray],
        table_z: float,
        table_margin_m: float,
        min_points_between_pads: int,
        occlusion: OcclusionRule,
    ) -> None:
        self.hand = hand
        self._table_limit = float(table_z) + table_margin_m
        self._min_between = min_points_between_pads
        self._occlusion = occlusion
        self._ids = sorted(points_by_id)
        clouds = [np.asarray(points_by_id[i], float).reshape(-1, 3) for i in self._ids]
        self._clouds_t = [np.ascontiguousarray(c.T) for c in clouds]
        self._aabbs = np.array(
            [
                (c.min(axis=0), c.max(axis=0)) if len(c) else (np.full(3, np.inf),) * 2
                for c in clouds
            ]
        ).reshape(-1, 2, 3)  # (K, 2, 3)
        self._ball_centre, self._ball_radius = hand.bounding_ball()
        self._corners = hand.swept_corners()

    def statuses(
        self, oid: int, T_world_hands: Sequence[np.ndarray]
    ) -> list[tuple[HandStatus, tuple[int, ...]]]:
        """Status and sorted blocker ids of each hand pose grasping object `oid`.

        Args:
            oid: the grasped object.
            T_world_hands: (4, 4) poses of the `panda_hand` frame [m].

        Returns:
            Per pose, in order: "table_collision", "self_collision" or "empty" with no
            blockers, else "blocked" with the objects whose points or regions lie in the hand
            or between the fingers, or "valid" with none.
        """
        n = len(T_world_hands)
        out: list[tuple[HandStatus, tuple[int, ...]]] = [("table_collision", ())] * n
        if n == 0:
            return out
        T = np.asarray(T_world_hands, float).reshape(n, 4, 4)
        lowest = (T[:, 2, :3] @ self._corners.T).min(axis=1) + T[:, 2, 3]
        kept = np.nonzero(lowest >= self._table_limit)[0].tolist()  # poses clear of the table
        if not kept:
            return out
        R, t = T[kept, :3, :3], T[kept, :3, 3]
        R_t = R.transpose(0, 2, 1)
        # Objects whose box touches the ball around the hand at each pose: (poses, K).
        centre = t + R @ self._ball_centre
        closest = np.clip(centre[:, None], self._aabbs[None, :, 0], self._aabbs[None, :, 1])
        near = np.linalg.norm(closest - centre[:, None], axis=2) <= self._ball_radius
        locals_t: list[np.ndarray] = []  # (3, poses near k x points of k) per object k
        poses: list[np.ndarray] = []
        labels: list[np.ndarray] = []
        for k in np.nonzero(near.any(axis=0))[0].tolist():
            at = np.nonzero(near[:, k])[0]
            cloud = self._clouds_t[k]  # (3, m)
            local = R_t[at] @ (cloud[None] - t[at, :, None])  # (poses, 3, m) in the hand frame
            locals_t.append(local.transpose(1, 0, 2).reshape(3, -1))
            poses.append(np.repeat(at, cloud.shape[1]))
            labels.append(np.full(len(at) * cloud.shape[1], self._ids[k]))
        pose = np.concatenate(poses) if poses else np.zeros(0, int)  # kept pose of each point
        label = np.concatenate(labels) if labels else np.zeros(0, int)
        points_t = np.concatenate(locals_t, axis=1) if locals_t else np.zeros((3, 0))
        _, in_gap, in_body = self.hand.classify(points_t)
        own = label == oid
        touched = np.bincount(pose[in_body & own], minlength=len(kept)) > 0
        between = np.bincount(pose[in_gap & own], minlength=len(kept))
        hit = ~own & (in_body | in_gap)
        stride = int(label.max(initial=0)) + 1
        pairs = np.unique(pose[hit] * stride + label[hit])  # (pose, id) pairs, by pose then id
        starts = np.searchsorted(pairs, np.arange(len(kept) + 1) * stride)
        clear: list[int] = []  # kept poses that pass the own-point tests
        for j, i in enumerate(kept):
            if touched[j]:
                out[i] = ("self_collision", ())
            elif between[j] < self._min_between:
                out[i] = ("empty", ())
            else:
                clear.append(j)
        regions = self._occlusion.blockers_of_poses(oid, T[[kept[j] for j in clear]])
        for j, in_regions in zip(clear, regions, strict=True):
            blockers = {int(b) % stride for b in pairs[starts[j] : starts[j + 1]]} | in_regions
            out[kept[j]] = ("blocked" if blockers else "valid", tuple(sorted(blockers)))
        return out
