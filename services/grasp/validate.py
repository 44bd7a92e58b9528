"""Validation of one grasp candidate against the scene's surface points, the table and IK.

The hand is the box model of `hand.py` at the pre-close opening, inflated by a margin and
swept back to the pre-grasp pose so the straight approach is covered as well.

Checks run cheap first: hand vs table, hand vs points (self collision / empty / blocked),
then IK of the grasp, the arm's capsules vs the table, IK of the pre-grasp.

Point tests work on partial (single-view) clouds: the object must have visible points between
the fingers (its top or front face counts, the faces under the pads may be hidden); none of
its points may lie in the inflated, swept finger and palm boxes (a too-wide object's top face
reaches into the fingers' path down beside it); any other object's point in the hand or
between the fingers blocks the grasp.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import coal
import numpy as np
import pinocchio as pin

from protocol.errors import ConfigError
from services.grasp.candidates import Candidate
from services.grasp.hand import HandModel
from services.robot.kinematics import solve_ik_multi
from services.robot.model import RobotModel

GraspStatus = Literal[
    "valid", "blocked", "unreachable", "table_collision", "self_collision", "empty"
]
_FLIP_ABOUT_Z = np.diag([-1.0, -1.0, 1.0, 1.0])  # same parallel grasp, fingers swapped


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
    ik_max_iters: int = 100  # IK iteration budget per seed
    try_flipped: bool = True  # retry IK with the hand turned 180 deg about its approach axis

    def __post_init__(self) -> None:
        if not 0.0 < self.pre_close_opening_m <= 0.08:
            raise ConfigError(
                "pre_close_opening_m must be in (0, 0.08]", got=self.pre_close_opening_m
            )
        if self.pregrasp_distance_m < 0.0 or self.hand_margin_m < 0.0:
            raise ConfigError("pregrasp_distance_m and hand_margin_m must be >= 0")


@dataclass(frozen=True)
class GraspResult:
    """Outcome of validating one candidate.

    Attributes:
        candidate: the candidate as generated.
        status: first failed check, or "blocked" / "valid" when all others passed.
        blocking_ids: other objects with points in the hand volume or between the fingers.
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


class ArmTableCheck:
    """Lowest point of the arm's collision capsules (`robot.capsules`) above the table."""

    def __init__(self, robot: RobotModel, exempt_links: tuple[str, ...]) -> None:
        self.robot = robot
        self._data = robot.model.createData()
        kept = [
            g
            for g in robot.capsules.geometryObjects
            if robot.model.frames[g.parentFrame].name not in exempt_links
        ]
        self._joint = np.array([g.parentJoint for g in kept])
        self._p_joint = np.array([g.placement.translation for g in kept])  # centre in joint [m]
        self._axis_joint = np.array([g.placement.rotation[:, 2] for g in kept])
        self._radius = np.array([g.geometry.radius for g in kept])
        self._half_len = np.array([getattr(g.geometry, "halfLength", 0.0) for g in kept])
        self._is_cylinder = np.array([isinstance(g.geometry, coal.Cylinder) for g in kept])

    def lowest_z(self, arm_q: np.ndarray, finger_m: float) -> float:
        """World z of the lowest capsule point [m] at arm joints `arm_q` [rad]."""
        model, data = self.robot.model, self._data
        pin.forwardKinematics(model, data, self.robot.full_q(arm_q, finger_m))
        rot_z = np.array([data.oMi[j].rotation[2] for j in range(model.njoints)])  # (J, 3)
        trans_z = np.array([data.oMi[j].translation[2] for j in range(model.njoints)])
        centre_z = trans_z[self._joint] + np.einsum("ij,ij->i", rot_z[self._joint], self._p_joint)
        axis_z = np.abs(np.einsum("ij,ij->i", rot_z[self._joint], self._axis_joint))
        ring = np.where(
            self._is_cylinder, self._radius * np.sqrt(np.clip(1 - axis_z**2, 0, 1)), self._radius
        )
        return float(np.min(centre_z - self._half_len * axis_z - ring))


class GraspValidator:
    """Validates candidates of any object against one scene snapshot.

    Args:
        robot: the shared robot model.
        config: check thresholds.
        points_by_id: surface points of every object, world frame [m], keyed by object id.
        table_z: table top height [m].
    """

    def __init__(
        self,
        robot: RobotModel,
        config: ValidationConfig,
        points_by_id: dict[int, np.ndarray],
        table_z: float,
    ) -> None:
        self.robot = robot
        self.config = config
        self.table_z = float(table_z)
        self.hand = HandModel.from_robot(
            robot, config.pre_close_opening_m, config.hand_margin_m, config.pregrasp_distance_m
        )
        self._ids = sorted(points_by_id)
        self._clouds = [np.asarray(points_by_id[i], float).reshape(-1, 3) for i in self._ids]
        self._clouds_t = [np.ascontiguousarray(c.T) for c in self._clouds]
        self._aabbs = np.array(
            [
                (c.min(axis=0), c.max(axis=0)) if len(c) else (np.full(3, np.inf),) * 2
                for c in self._clouds
            ]
        )  # (K, 2, 3)
        self._ball_centre, self._ball_radius = self.hand.bounding_ball()
        self._corners = self.hand.swept_corners()
        self._arm = ArmTableCheck(robot, config.table_exempt_links)

    def _near_points(self, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (3, n) and labels (n,) of objects whose box touches the hand's ball."""
        closest = np.clip(centre, self._aabbs[:, 0], self._aabbs[:, 1])
        near = np.nonzero(np.linalg.norm(closest - centre, axis=1) <= self._ball_radius)[0]
        if len(near) == 0:
            return np.zeros((3, 0)), np.zeros(0, int)
        points = np.concatenate([self._clouds_t[k] for k in near], axis=1)
        labels = np.concatenate([np.full(len(self._clouds[k]), self._ids[k]) for k in near])
        return points, labels

    def geometry_status(
        self, oid: int, T_world_hand: np.ndarray
    ) -> tuple[GraspStatus, tuple[int, ...]]:
        """Hand vs table and vs surface points, no IK: status and blocking object ids."""
        R, t = T_world_hand[:3, :3], T_world_hand[:3, 3]
        if float(np.min(self._corners @ R[2])) + t[2] < self.table_z + self.config.table_margin_m:
            return "table_collision", ()
        points, labels = self._near_points(t + R @ self._ball_centre)
        _, in_gap, in_body = self.hand.classify(R.T @ (points - t[:, None]))
        own = labels == oid
        if np.any(in_body & own):
            return "self_collision", ()
        if np.count_nonzero(in_gap & own) < self.config.min_points_between_pads:
            return "empty", ()
        blockers = np.unique(labels[~own & (in_body | in_gap)])
        return ("blocked" if len(blockers) else "valid"), tuple(int(b) for b in blockers)

    def _arm_clear(self, arm_q: np.ndarray) -> bool:
        lowest = self._arm.lowest_z(arm_q, 0.5 * self.hand.opening_m)
        return lowest >= self.table_z + self.config.arm_table_margin_m

    def validate(self, oid: int, candidate: Candidate, seeds: list[np.ndarray]) -> GraspResult:
        """Run all checks on one candidate of object `oid`, cheap ones first.

        Args:
            oid: id of the object the candidate grasps.
            candidate: the grasp hypothesis.
            seeds: IK seeds (7 joints [rad]) tried in order.

        Returns:
            The result with status, blocking ids and, when reachable, both IK solutions.
        """
        T = candidate.T_world_hand
        back = np.eye(4)
        back[2, 3] = -self.config.pregrasp_distance_m
        status, blockers = self.geometry_status(oid, T)
        if status not in ("valid", "blocked"):
            return GraspResult(candidate, status, blockers, T, T @ back)
        poses = [T, T @ _FLIP_ABOUT_Z] if self.config.try_flipped else [T]
        iters = self.config.ik_max_iters
        table_hit = False
        for T_try in poses:
            q_grasp = solve_ik_multi(self.robot, T_try, seeds, max_iters=iters)
            if q_grasp is None:
                continue
            if not self._arm_clear(q_grasp):
                table_hit = True
                continue
            T_pre = T_try @ back
            q_pre = solve_ik_multi(self.robot, T_pre, [q_grasp, *seeds], max_iters=iters)
            if q_pre is None:
                continue
            if not self._arm_clear(q_pre):
                table_hit = True
                continue
            return GraspResult(candidate, status, blockers, T_try, T_pre, q_grasp, q_pre)
        failed: GraspStatus = "table_collision" if table_hit else "unreachable"
        return GraspResult(candidate, failed, blockers, T, T @ back)
