"""Pick plans: approach, grasp, extraction and deposition motions for one object.

For each candidate grasp in order, the five motions below are planned; the first grasp for
which all succeed is returned, otherwise `PlanningFailed` lists what failed per grasp.

1. approach: OMPL from the start to the pre-grasp, clear of every point (target included).
2. grasp: straight hand line to the grasp pose; the target's points are left out so the
   fingers may touch it.
3. extraction: straight lift along world z with the target attached to the hand, at least
   `lift_height_m` and as far as needed for the target's bottom to clear the tops of the
   neighbours beside it (a box pulled from between taller boxes).
4. deposition: OMPL from the lift end to a hand-down pose above the bin, target attached,
   then straight down to release it just above what lies in the bin (`deposit.py`).
5. retreat: the open hand straight up until its fingers are above the released object.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from protocol.errors import InvalidRequest, PlanningFailed
from services.motion.cartesian import CartesianPlanner
from services.motion.deposit import DepositLimits, plan_deposit, retreat_m
from services.motion.global_planner import GlobalPlanner
from services.motion.occluded import OccludedSpace
from services.motion.pick_config import PickConfig
from services.motion.scene import (
    Grasp,
    PickScene,
    attach,
    bin_from_description,
    checked_grasp,
    neighbour_top_z,
)
from services.motion.timing import time_parameterize
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.kinematics import fk_hand, seeds_toward, solve_ik_multi
from services.robot.model import RobotModel

__all__ = ["PickConfig", "PickPlan", "PickPlanner", "Segment"]

GripperAction = str  # "none" | "close" | "open"


@dataclass(frozen=True)
class Segment:
    """One timed motion of a plan.

    Attributes:
        name: "approach", "grasp", "extraction", "deposition" or "move".
        times_s: waypoint times from the segment start [s], (N,).
        q_rad: arm joints [rad], (N, 7).
        gripper_after: gripper command once the motion ends: "none", "close" or "open".
        planning_time_s: time spent planning this segment [s].
    """

    name: str
    times_s: np.ndarray
    q_rad: np.ndarray
    gripper_after: GripperAction
    planning_time_s: float


@dataclass(frozen=True)
class PickPlan:
    """The four segments of one pick.

    Attributes:
        object_id: the picked object.
        grasp_index: index of the grasp that worked in the request's list.
        width_m: gripper opening of that grasp [m].
        segments: approach, grasp, extraction, deposition.
        failed_grasps: why each earlier grasp was rejected.
        planning_time_s: total planning time including failed grasps [s].
    """

    object_id: int
    grasp_index: int
    width_m: float
    segments: tuple[Segment, ...]
    failed_grasps: tuple[str, ...]
    planning_time_s: float


CARRYING = ("extraction", "deposition")  # segments that move with the object in the hand


class PickPlanner:
    """Plans picks and plain moves for one robot.

    Args:
        robot: shared robot model.
        config: limits and margins.
    """

    def __init__(self, robot: RobotModel, config: PickConfig) -> None:
        self.robot = robot
        self.config = config
        self.collision = RobotCollision(robot)
        self.global_planner = GlobalPlanner(robot, self.collision, config.planner)
        self.cartesian = CartesianPlanner(robot, self.collision, config.cartesian)
        self._deposit_limits = DepositLimits(
            place_height_m=config.place_height_m,
            place_clearance_m=config.place_clearance_m,
            release_height_m=config.release_height_m,
            fill_margin_m=config.fill_margin_m,
            fill_step_m=config.fill_step_m,
            grid_n=config.place_grid_n,
            max_tries=config.max_place_tries,
        )

    def _timed(self, name: str, q_rad: np.ndarray, gripper: GripperAction, t0: float) -> Segment:
        timing = self.config.timing
        if name in CARRYING:
            f = self.config.carry_speed_factor
            timing = replace(
                timing,
                velocity_scale=timing.velocity_scale * f,
                acceleration_scale=timing.acceleration_scale * f,
                jerk_scale=timing.jerk_scale * f,
            )
        timed = time_parameterize(q_rad, self.robot.velocity_limit_rad_s, timing)
        return Segment(name, timed.times_s, timed.q_rad, gripper, time.perf_counter() - t0)

    def _scene(self, points_by_id, object_id, bin_description, table_z, occluded=None) -> PickScene:
        cfg = self.config
        return PickScene.build(
            points_by_id,
            object_id,
            bin_from_description(bin_description),
            bin_spacing_m=cfg.bin_point_spacing_m,
            contact_m=cfg.contact_m,
            table_z_m=table_z,
            occluded=occluded if cfg.avoid_occluded else None,
            hull_reach_m=cfg.hull_reach_m,
            hull_clear_m=cfg.hull_clear_m,
        )

    def plan_to(
        self,
        start_q: np.ndarray,
        goal_q: np.ndarray,
        points_by_id: dict[int, np.ndarray],
        table_z: float = 0.0,
        bin: tuple | None = None,
    ) -> Segment:
        """A timed collision-free move to a named pose (e.g. the observe pose)."""
        t0 = time.perf_counter()
        cfg = self.config
        scene = CollisionScene(
            tree=self._scene(points_by_id, None, bin, table_z).all_tree,
            margin_m=cfg.margin_m,
            table_z_m=table_z,
            table_margin_m=cfg.table_margin_m,
        )
        planner = GlobalPlanner(
            self.robot, self.collision, replace(cfg.planner, time_limit_s=cfg.move_time_limit_s)
        )
        escape = self._escape_up(np.asarray(start_q, float), scene)
        path = planner.plan(escape[-1], goal_q, scene)
        return self._timed("move", np.vstack([escape[:-1], path.q_rad]), "none", t0)

    def _escape_up(self, start_q: np.ndarray, scene: CollisionScene) -> np.ndarray:
        """Joint path raising the hand straight up until `scene` is clear (just `start_q`
        when it already is). A start in contact happens after a release into the bin: the
        open fingers still reach among what lies there, which the scene sees only in part.

        Raises:
            PlanningFailed: still in collision `max_escape_m` [m] higher.
        """
        if self.collision.is_valid(start_q, scene):
            return start_q[None, :]
        free = CollisionScene(tree=None, margin_m=0.0, table_z_m=None)  # self-collision only
        step, cfg = 0.02, self.config
        path = start_q[None, :]
        for _ in range(round(cfg.max_escape_m / step)):
            up = self.cartesian.offset(path[-1], np.array([0.0, 0.0, step]), free, frame="world")
            path = np.vstack([path, up.q_rad[1:]])
            if self.collision.is_valid(path[-1], scene):
                return path
        raise PlanningFailed(
            "move: the start is in collision and stays so when the hand is raised",
            max_escape_m=cfg.max_escape_m,
            clearance_m=self.collision.diagnose(path[-1], scene),
        )

    def plan(
        self,
        start_q: np.ndarray,
        grasps: list[Grasp],
        object_id: int,
        points_by_id: dict[int, np.ndarray],
        table_z: float,
        bin: tuple,
        occluded: OccludedSpace | None = None,
    ) -> PickPlan:
        """Plan the four pick motions with the first grasp that allows all of them.

        Args:
            start_q: current arm joints [rad], (7,).
            grasps: candidates in preference order: (T_world_hand (4, 4), q_grasp (7,)
                [rad], q_pregrasp (7,) [rad] or None, width_m [m]).
            object_id: the object to pick; must be a key of `points_by_id`.
            points_by_id: world-frame surface points of every object [m], (N, 3) each.
            table_z: table top height [m].
            bin: (centre of the inner floor (3,) [m], inner size (2,) or (3,) [m],
                wall height [m]).
            occluded: the occluded voxels of this pick (`OccludedSpace.of`); None plans
                against the seen surfaces only.

        Raises:
            NotFound: `object_id` has no points.
            InvalidRequest: malformed grasps, points or bin.
            PlanningFailed: every grasp failed; `failures` says which motion and why.
        """
        t_start = time.perf_counter()
        if not grasps:
            raise InvalidRequest("no grasps to try", object_id=object_id)
        scene = self._scene(points_by_id, object_id, bin, table_z, occluded)
        if scene.bin_box is None:
            raise InvalidRequest("a pick needs the deposit bin", object_id=object_id)
        failures: list[str] = []
        for index, grasp in enumerate(grasps):
            try:
                segments = self._plan_grasp(start_q, grasp, scene, table_z)
            except PlanningFailed as exc:
                failures.append(f"grasp {index}: {exc}")
                continue
            return PickPlan(
                object_id,
                index,
                float(grasp[3]),
                segments,
                tuple(failures),
                time.perf_counter() - t_start,
            )
        raise PlanningFailed(
            "no grasp allows all four pick motions",
            object_id=object_id,
            grasps=len(grasps),
            failures=failures,
            time_s=round(time.perf_counter() - t_start, 3),
        )

    def _plan_grasp(
        self, start_q: np.ndarray, grasp: Grasp, scene: PickScene, table_z: float
    ) -> tuple[Segment, ...]:
        """The four segments for one grasp; raises PlanningFailed naming the failed motion."""
        cfg = self.config
        T_world_grasp, q_grasp, q_pre, width_m = checked_grasp(grasp)
        closed_m = float(np.clip(width_m / 2.0, 0.0, 0.04))
        if q_pre is None:
            T_pre = T_world_grasp.copy()
            T_pre[:3, 3] -= cfg.pregrasp_distance_m * T_world_grasp[:3, 2]
            q_pre = solve_ik_multi(
                self.robot, T_pre, [q_grasp, *seeds_toward(self.robot, T_pre[:3, 3])]
            )
            if q_pre is None:
                raise PlanningFailed("approach: no IK solution for the pre-grasp pose")
        free = CollisionScene(
            tree=scene.all_tree,
            margin_m=cfg.margin_m,
            table_z_m=table_z,
            table_margin_m=cfg.table_margin_m,
        )
        near = CollisionScene(
            tree=scene.others_tree,
            margin_m=cfg.grasp_margin_m,
            table_z_m=table_z,
            table_margin_m=cfg.grasp_table_margin_m,
        )

        t0 = time.perf_counter()
        approach = self._global("approach", start_q, q_pre, free, cfg.approach_time_limit_s)
        approach_seg = self._timed("approach", approach, "open", t0)

        t0 = time.perf_counter()
        line = self._cartesian("grasp", q_pre, T_world_grasp, near)
        grasp_seg = self._timed("grasp", line, "close", t0)

        t0 = time.perf_counter()
        T_world_hand = fk_hand(self.robot, line[-1])
        attached = attach(scene.target_m, T_world_hand, cfg.attached_voxel_m)
        lift_scene = replace(
            near,
            tree=scene.lift_tree,
            finger_m=closed_m,
            attached_hand_m=attached,
            attached_radius_m=cfg.attached_radius_m,
            attached_vs_table=False,
        )
        T_lift = T_world_hand.copy()
        T_lift[2, 3] += self._lift_m(scene)
        lift = self._cartesian("extraction", line[-1], T_lift, lift_scene)
        lift_seg = self._timed("extraction", lift, "none", t0)

        t0 = time.perf_counter()
        # From here the object travels rebuilt: the hull of its points and own region.
        attached = attach(scene.target_hull_m, T_world_hand, cfg.attached_voxel_m)
        carry = replace(
            free,
            tree=scene.carry_tree,
            finger_m=closed_m,
            attached_hand_m=attached,
            attached_radius_m=cfg.attached_radius_m,
        )
        # Lowered into the bin, the object is released just above what lies under it
        # (dropped from above the walls, a tall object topples out of the bin).
        release = plan_deposit(
            self.robot,
            self.collision,
            self.cartesian,
            lift[-1],
            attached,
            scene,
            carry,
            self._deposit_limits,
        )
        deposit = self._global(
            "deposition", lift[-1], release.q_place_rad, carry, cfg.deposit_time_limit_s
        )
        deposit = np.vstack([deposit, release.q_lower_rad[1:]])
        deposit_seg = self._timed("deposition", deposit, "open", t0)

        t0 = time.perf_counter()
        up_m = retreat_m(
            release.lower_m,
            attached,
            cfg.attached_radius_m,
            self.collision.finger_tip_m,
            cfg.retreat_clearance_m,
        )
        # Inside the bin the table plane does not extend there; the bin's walls and floor
        # are obstacle points of the scene, so only the table check is dropped.
        released = replace(free, tree=scene.others_tree, table_z_m=None)
        up = self._cartesian_offset("retreat", deposit[-1], up_m, released)
        retreat_seg = self._timed("retreat", up, "none", t0)
        return approach_seg, grasp_seg, lift_seg, deposit_seg, retreat_seg

    def _lift_m(self, scene: PickScene) -> float:
        """Extraction length [m]: `lift_height_m`, or more until the target's bottom clears
        the neighbours beside it by the carry clearance (capped at `max_lift_height_m`).

        The target counts as rebuilt (`target_hull_m`): the deposition carries it so and
        starts where the lift ends."""
        cfg = self.config
        reach_m = cfg.attached_radius_m + cfg.margin_m + cfg.lift_clearance_m
        body = scene.target_hull_m if len(scene.target_hull_m) else scene.target_m
        top_z = neighbour_top_z(body, scene.others_tree, reach_m)
        if top_z is None:
            return cfg.lift_height_m
        needed_m = top_z + reach_m - float(body[:, 2].min())
        return float(np.clip(needed_m, cfg.lift_height_m, cfg.max_lift_height_m))

    def _cartesian_offset(self, name, start_q, up_m: float, scene) -> np.ndarray:
        """Joint path moving the hand vertically by `up_m` [m] (negative = down)."""
        try:
            return self.cartesian.offset(
                start_q, np.array([0.0, 0.0, up_m]), scene, frame="world"
            ).q_rad
        except PlanningFailed as exc:
            raise PlanningFailed(f"{name}: {exc.message}", **exc.evidence) from exc

    def _global(self, name, start_q, goal_q, scene, time_limit_s) -> np.ndarray:
        planner = GlobalPlanner(
            self.robot, self.collision, replace(self.config.planner, time_limit_s=time_limit_s)
        )
        try:
            return planner.plan(start_q, goal_q, scene).q_rad
        except PlanningFailed as exc:
            raise PlanningFailed(f"{name}: {exc.message}", **exc.evidence) from exc

    def _cartesian(self, name, start_q, T_world_goal, scene) -> np.ndarray:
        try:
            return self.cartesian.line(start_q, T_world_goal, scene).q_rad
        except PlanningFailed as exc:
            raise PlanningFailed(f"{name}: {exc.message}", **exc.evidence) from exc
