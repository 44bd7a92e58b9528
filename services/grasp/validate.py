"""Validation of one grasp candidate against the scene's points and occlusion, table and IK.

The hand is the box model of `hand.py` at the pre-close opening, inflated by a margin and
swept back to the pre-grasp pose so the straight approach is covered as well.

Checks run cheap first: hand vs table, hand vs points (self collision / empty / blocked),
hand vs other objects' occlusion regions (blocked, `occluded.py`) - these need no IK and
run in `hand_check.py`, for all of an object's candidates at once - then IK of the grasp,
the arm's capsules vs the table, IK of the pre-grasp, and the arm's links at both IK
configurations vs the objects' points and regions (blocked or self collision,
`arm_clearance.py`). An arm that touches an object the hand does not is first given other
IK solutions (each seed alone, and the 180 deg flip: wrist and elbow land elsewhere)
before the grasp is called blocked by it.

Point tests work on partial (single-view) clouds: the object must have visible points between
the fingers (its top or front face counts, the faces under the pads may be hidden); none of
its points may lie in the inflated, swept finger and palm boxes (a too-wide object's top face
reaches into the fingers' path down beside it); any other object's point in the hand or
between the fingers blocks the grasp.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from protocol.errors import ConfigError
from protocol.messages.volume import OcclusionVolume
from services.grasp.arm_clearance import ArmClearance, ArmTableCheck
from services.grasp.candidates import Candidate
from services.grasp.hand import HandModel
from services.grasp.hand_check import HandCheck
from services.grasp.memo import Memo
from services.grasp.occluded import OccludedRegions, OcclusionRule
from services.robot.kinematics import solve_ik
from services.robot.model import RobotModel

GraspStatus = Literal[
    "valid", "blocked", "unreachable", "table_collision", "self_collision", "empty"
]
_FLIP_ABOUT_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # same parallel grasp, fingers swapped
# A candidate no IK solution survives fails with the furthest check any solution reached.
_FAILURE_RANK: tuple[GraspStatus, ...] = ("unreachable", "table_collision", "self_collision")


@dataclass(frozen=True)
class ValidationConfig:
    """Thresholds of the grasp validity checks."""

    pre_close_opening_m: float = 0.08  # finger opening during the approach: Panda fully open [m]
    hand_margin_m: float = 0.004  # hand boxes inflated by this against surface points [m]
    # Target points required between the fingers, palm face to finger tips: on a single-view
    # cloud the faces under the pads are often hidden, the top face between them is not.
    min_points_between_pads: int = 8
    table_margin_m: float = 0.004  # hand box corners kept this far above the table [m]
    arm_table_margin_m: float = 0.01  # arm capsules kept this far above the table [m]
    pregrasp_distance_m: float = 0.10  # pre-grasp pose this far back along the approach [m]
    # Links whose capsules skip the arm-table check: the base stands on the pedestal; the hand
    # and fingers are checked with the finer box model instead.
    table_exempt_links: tuple[str, ...] = (
        "panda_link0",
        "panda_link1",
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
    )
    # Links whose capsules skip the arm-vs-objects check (rule 5): link0 and link1 stand on
    # the pedestal (link1 only turns about the base's vertical axis, the same column for
    # every grasp); the hand and fingers are checked with the finer box model instead.
    clearance_exempt_links: tuple[str, ...] = (
        "panda_link0",
        "panda_link1",
        "panda_hand",
        "panda_leftfinger",
        "panda_rightfinger",
    )
    # Arm capsules kept this far from other objects' points and occluded voxels [m]: the
    # clearance motion planning keeps from neighbours on the grasp line
    # (`PickConfig.grasp_margin_m`), so a grasp valid here is not refused there.
    arm_margin_m: float = 0.003
    # Octree cell holding each surface point in the arm check [m]: a point counts as its
    # 2 mm cell, at most 3.5 mm more clearance than `arm_margin_m`.
    arm_point_cell_m: float = 0.002
    ik_max_iters: int = 100  # IK iteration budget per seed
    try_flipped: bool = True  # retry IK with the hand turned 180 deg about its approach axis

    def __post_init__(self) -> None:
        if not 0.0 < self.pre_close_opening_m <= 0.08:
            raise ConfigError(
                "pre_close_opening_m must be in (0, 0.08]", got=self.pre_close_opening_m
            )
        if self.pregrasp_distance_m < 0.0 or self.hand_margin_m < 0.0:
            raise ConfigError("pregrasp_distance_m and hand_margin_m must be >= 0")
        if self.arm_margin_m < 0.0 or self.arm_point_cell_m <= 0.0:
            raise ConfigError(
                "arm_margin_m must be >= 0 and arm_point_cell_m > 0",
                arm_margin_m=self.arm_margin_m,
                arm_point_cell_m=self.arm_point_cell_m,
            )


@dataclass(frozen=True)
class GraspResult:
    """Outcome of validating one candidate.

    Attributes:
        candidate: the candidate as generated.
        status: first failed check, or "blocked" / "valid" when all others passed.
        blocking_ids: other objects with points or occlusion-region voxels in the hand volume
            or between the fingers, or touched by the arm's links at the IK solutions.
        T_world_hand: (4, 4) grasp pose actually solved (the candidate or its 180 deg flip) [m].
        T_world_pregrasp: (4, 4) pose `pregrasp_distance_m` back along the approach [m].
        q_grasp_rad: (7,) arm joints at the grasp, None unless IK succeeded [rad].
        q_pregrasp_rad: (7,) arm joints at the pre-grasp, None unless IK succeeded [rad].
    """

    candidate: Candidate
    status: GraspStatus
    blocking_ids: tuple[int, ...]
    T_world_hand: np.ndarray
    T_world_pregrasp: np.ndarray
    q_grasp_rad: np.ndarray | None = None
    q_pregrasp_rad: np.ndarray | None = None

    @property
    def reachable(self) -> bool:
        """IK-feasible and table-clear: the grasps that count for blocked-by relations."""
        return self.status in ("valid", "blocked")


class GraspValidator:
    """Validates candidates of any object against one scene snapshot.

    Args:
        robot: the shared robot model.
        config: check thresholds.
        points_by_id: surface points of every object, world frame [m], keyed by object id.
        table_z: table top height [m].
        occlusion: the scene's occlusion volume; None: no region blocks (rule 4 and the
            region part of rule 5 do nothing).
        ik_memo: IK solves by pose and seed to share (the planner's, across requests; it
            must hold solves of this `robot` and `config` only); None: this validator's own.
    """

    def __init__(
        self,
        robot: RobotModel,
        config: ValidationConfig,
        points_by_id: dict[int, np.ndarray],
        table_z: float,
        occlusion: OcclusionVolume | None = None,
        ik_memo: Memo[np.ndarray | None] | None = None,
    ) -> None:
        self.robot = robot
        self.config = config
        self.table_z = float(table_z)
        self.hand = HandModel.from_robot(
            robot, config.pre_close_opening_m, config.hand_margin_m, config.pregrasp_distance_m
        )
        # IK by (pose, seed): this validator's own, or the planner's memo across requests
        self._solved: Memo[np.ndarray | None] = Memo(1 << 16) if ik_memo is None else ik_memo
        self._back = np.eye(4)  # grasp -> pre-grasp: back along the approach axis
        self._back[2, 3] = -config.pregrasp_distance_m
        self._arm = ArmTableCheck(robot, config.table_exempt_links)
        regions = OccludedRegions.of(occlusion)
        self._hand_check = HandCheck(
            self.hand,
            points_by_id,
            table_z,
            config.table_margin_m,
            config.min_points_between_pads,
            OcclusionRule(self.hand, regions),
        )
        self._clearance = ArmClearance(
            robot,
            points_by_id,
            regions,
            config.arm_margin_m,
            config.arm_point_cell_m,
            config.clearance_exempt_links,
        )

    def geometry_status(
        self, oid: int, T_world_hand: np.ndarray
    ) -> tuple[GraspStatus, tuple[int, ...]]:
        """Hand vs table, surface points and occlusion regions, no IK: status and blockers."""
        return self._hand_check.statuses(oid, [T_world_hand])[0]

    def geometry_statuses(
        self, oid: int, candidates: Sequence[Candidate]
    ) -> Sequence[tuple[GraspStatus, tuple[int, ...]]]:
        """`geometry_status` of every candidate of object `oid`, in order (one batch)."""
        return self._hand_check.statuses(oid, [c.T_world_hand for c in candidates])

    def _arm_clear(self, arm_q: np.ndarray) -> bool:
        lowest = self._arm.lowest_z(arm_q, 0.5 * self.hand.opening_m)
        return lowest >= self.table_z + self.config.arm_table_margin_m

    def _solve(self, T_world_hand: np.ndarray, seeds: Sequence[np.ndarray]) -> np.ndarray | None:
        """`solve_ik_multi` with each seed's solve remembered: later trials, the flip and the
        pre-grasp retry the same pose from the same seeds."""
        pose = T_world_hand.tobytes()
        for q_seed in seeds:
            key = pose + np.asarray(q_seed, float).tobytes()
            solve = functools.partial(
                solve_ik, self.robot, T_world_hand, q_seed, max_iters=self.config.ik_max_iters
            )
            q = self._solved.get_or_make(key, solve)
            if q is not None:
                return q.copy()  # the memo's own stays as it was solved
        return None

    def _reach(
        self, T_try: np.ndarray, seeds: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray] | GraspStatus:
        """Table-clear IK solutions (7,) of the grasp and its pre-grasp [rad], or why not."""
        q_grasp = self._solve(T_try, seeds)
        if q_grasp is None:
            return "unreachable"
        if not self._arm_clear(q_grasp):
            return "table_collision"
        T_pre = T_try @ self._back
        q_pre = self._solve(T_pre, [q_grasp, *seeds])
        if q_pre is None:
            return "unreachable"
        if not self._arm_clear(q_pre):
            return "table_collision"
        return q_grasp, q_pre

    def validate(
        self,
        oid: int,
        candidate: Candidate,
        seeds: list[np.ndarray],
        hand: tuple[GraspStatus, tuple[int, ...]] | None = None,
    ) -> GraspResult:
        """Run all checks on one candidate of object `oid`, cheap ones first.

        IK solutions are tried for the pose and its 180 deg flip, each first from all
        `seeds` in order and, when a link other than the hand-rigid wrist touches an
        object the hand does not already touch, again from each later seed alone (the
        elbow lands elsewhere): an awkward solution inherited from a neighbouring grasp's
        seed must not invent a blocker. The first solution whose arm adds no blocker is
        kept; else the one with the fewest blockers in all. Solutions whose arm touches the
        object's own points are dropped.

        Args:
            oid: id of the object the candidate grasps.
            candidate: the grasp hypothesis.
            seeds: IK seeds (7 joints [rad]) tried in order.
            hand: the candidate's `geometry_status` when already known (a batch of them).

        Returns:
            The result with status, blocking ids and, when reachable, both IK solutions.
        """
        T = candidate.T_world_hand
        status, blockers = self.geometry_status(oid, T) if hand is None else hand
        if status not in ("valid", "blocked"):
            return GraspResult(candidate, status, blockers, T, T @ self._back)
        poses = [T, T @ _FLIP_ABOUT_Z] if self.config.try_flipped else [T]
        finger_m = 0.5 * self.hand.opening_m
        failed: GraspStatus = "unreachable"
        best: GraspResult | None = None
        for T_try in poses:
            trials = [seeds]
            for trial in trials:
                got = self._reach(T_try, trial)
                if isinstance(got, str):
                    failed = max(failed, got, key=_FAILURE_RANK.index)
                    continue
                q_grasp, q_pre = got
                arm = self._clearance.check(oid, [q_grasp, q_pre], finger_m)
                ids = tuple(sorted(set(blockers) | arm.blocking_ids))
                if not arm.own and len(ids) == len(blockers):
                    return GraspResult(
                        candidate, status, blockers, T_try, T_try @ self._back, q_grasp, q_pre
                    )
                if arm.own:
                    failed = "self_collision"
                elif best is None or len(ids) < len(best.blocking_ids):
                    T_pre = T_try @ self._back
                    best = GraspResult(candidate, "blocked", ids, T_try, T_pre, q_grasp, q_pre)
                if len(trials) == 1 and arm.ik_dependent:  # other elbows: later seeds alone
                    trials.extend([s] for s in seeds[1:])
        if best is not None:
            return best
        return GraspResult(candidate, failed, blockers, T, T @ self._back)
