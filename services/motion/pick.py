"""Pick plans: approach, grasp, extraction and deposition motions for one object.

For each candidate grasp in order, four motions are planned; the first grasp for which
all four succeed is returned, otherwise `PlanningFailed` lists what failed per grasp.

1. approach: OMPL from the start to the pre-grasp, clear of every point (target included).
2. grasp: straight hand line to the grasp pose; the target's points are left out so the
   fingers may touch it.
3. extraction: straight lift along world z with the target attached to the hand.
4. deposition: OMPL from the lift end to a hand-down pose above the bin, target attached.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from protocol.errors import ConfigError, InvalidRequest, PlanningFailed
from services.motion.cartesian import CartesianConfig, CartesianPlanner
from services.motion.global_planner import GlobalPlanner, GlobalPlannerConfig
from services.motion.scene import Grasp, PickScene, attach, bin_from_description, checked_grasp
from services.motion.timing import TimingConfig, time_parameterize
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.kinematics import fk_hand, seeds_toward, solve_ik_multi
from services.robot.model import RobotModel

GripperAction = str  # "none" | "close" | "open"


@dataclass(frozen=True)
class PickConfig:
    """Everything a pick plan is allowed to spend and must keep clear.

    Attributes:
        approach_time_limit_s: OMPL budget of the approach query [s].
        deposit_time_limit_s: OMPL budget of the deposition query [s].
        move_time_limit_s: OMPL budget of a `plan_to` query [s].
        margin_m: clearance from scene points and bin in the global motions [m].
        table_margin_m: clearance above the table in the global motions [m].
        grasp_margin_m: clearance from non-target points in the grasp and lift lines [m].
        grasp_table_margin_m: clearance above the table of the fingers near the grasp [m].
        attached_radius_m: sphere radius around each attached-object point [m].
        attached_voxel_m: voxel size the attached cloud is thinned to [m].
        pregrasp_distance_m: pre-grasp offset back along hand z, used when none is given [m].
        lift_height_m: extraction lift along world z [m].
        place_height_m: hand height above the bin floor at the place pose [m].
        place_clearance_m: attached object's bottom above the bin walls at the place [m].
        release_height_m: attached object's bottom above the bin floor at release [m].
        bin_point_spacing_m: sampling of the bin surfaces as obstacle points [m].
        contact_m: neighbour points this close to the target [m] and not above its top
            count as side contact and are ignored during the lift (which separates them).
        planner: OMPL settings (its time limit is overridden per query).
        cartesian: straight-line tracking settings.
        timing: velocity/acceleration scaling of every segment.
    """

    approach_time_limit_s: float = 2.0  # a few s per pick overall (motion brief)
    deposit_time_limit_s: float = 2.0  # same budget as the approach
    move_time_limit_s: float = 2.0  # observe/home moves are usually in free space
    margin_m: float = 0.01  # 1 cm over the point cloud's noise and capsule padding
    table_margin_m: float = 0.01  # same as margin_m
    grasp_margin_m: float = 0.003  # fingers pass close to neighbours by design
    grasp_table_margin_m: float = 0.0  # finger capsules reach 1.5 cm past the TCP
    attached_radius_m: float = 0.005  # half the attached voxel size
    attached_voxel_m: float = 0.01  # ~1 cm sampling keeps a 2000-point object < 200
    pregrasp_distance_m: float = 0.10  # grasp approach length (motion brief)
    lift_height_m: float = 0.15  # extraction lift (motion brief)
    place_height_m: float = 0.25  # hand over the bin floor (motion brief)
    place_clearance_m: float = 0.03  # object bottom over the bin walls
    release_height_m: float = 0.03  # object bottom over the bin floor (or contents) at release
    bin_point_spacing_m: float = 0.01  # below 2 x the thinnest capsule radius (1.5 cm)
    contact_m: float = 0.01  # touching neighbours in clutter, at cloud resolution
    planner: GlobalPlannerConfig = field(default_factory=GlobalPlannerConfig)
    cartesian: CartesianConfig = field(default_factory=CartesianConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)

    def __post_init__(self) -> None:
        for name in (
            "approach_time_limit_s",
            "deposit_time_limit_s",
            "move_time_limit_s",
            "attached_voxel_m",
            "lift_height_m",
            "place_height_m",
            "bin_point_spacing_m",
            "pregrasp_distance_m",
        ):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0", field=name, value=getattr(self, name))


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

    def _timed(self, name: str, q_rad: np.ndarray, gripper: GripperAction, t0: float) -> Segment:
        timed = time_parameterize(q_rad, self.robot.velocity_limit_rad_s, self.config.timing)
        return Segment(name, timed.times_s, timed.q_rad, gripper, time.perf_counter() - t0)

    def _scene(self, points_by_id, object_id, bin_description, table_z) -> PickScene:
        return PickScene.build(
            points_by_id,
            object_id,
            bin_from_description(bin_description),
            bin_spacing_m=self.config.bin_point_spacing_m,
            contact_m=self.config.contact_m,
            table_z_m=table_z,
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
        path = planner.plan(start_q, goal_q, scene)
        return self._timed("move", path.q_rad, "none", t0)

    def plan(
        self,
        start_q: np.ndarray,
        grasps: list[Grasp],
        object_id: int,
        points_by_id: dict[int, np.ndarray],
        table_z: float,
        bin: tuple,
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

        Raises:
            NotFound: `object_id` has no points.
            InvalidRequest: malformed grasps, points or bin.
            PlanningFailed: every grasp failed; `failures` says which motion and why.
        """
        t_start = time.perf_counter()
        if not grasps:
            raise InvalidRequest("no grasps to try", object_id=object_id)
        scene = self._scene(points_by_id, object_id, bin, table_z)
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
        T_lift[2, 3] += cfg.lift_height_m
        lift = self._cartesian("extraction", line[-1], T_lift, lift_scene)
        lift_seg = self._timed("extraction", lift, "none", t0)

        t0 = time.perf_counter()
        carry = replace(
            free,
            tree=scene.others_tree,
            finger_m=closed_m,
            attached_hand_m=attached,
            attached_radius_m=cfg.attached_radius_m,
        )
        q_place = self._place_q(lift[-1], attached, scene, carry)
        deposit = self._global("deposition", lift[-1], q_place, carry, cfg.deposit_time_limit_s)
        # Lower the object into the bin so that it is released just above the floor
        # (dropped from above the walls, a tall object topples out of the bin).
        lower_m = self._lowering_m(q_place, attached, scene.bin_fill_z_m)
        # Inside the bin the table plane does not extend there; the bin's walls and floor
        # are obstacle points of the scene, so only the table check is dropped.
        in_bin = replace(carry, table_z_m=None)
        if lower_m > 0.0:
            down = self._cartesian_offset("deposition", q_place, -lower_m, in_bin)
            deposit = np.vstack([deposit, down[1:]])
        deposit_seg = self._timed("deposition", deposit, "open", t0)

        t0 = time.perf_counter()
        segments = [approach_seg, grasp_seg, lift_seg, deposit_seg]
        if lower_m > 0.0:
            retreat_scene = replace(free, tree=scene.others_tree, table_z_m=None)
            up = self._cartesian_offset("retreat", deposit[-1], lower_m, retreat_scene)
            segments.append(self._timed("retreat", up, "none", t0))
        return tuple(segments)

    def _lowering_m(self, q_place: np.ndarray, attached_hand_m: np.ndarray, fill_z: float) -> float:
        """How far [m] to lower the hand from the place pose to release the object just
        above the bin floor or the highest object already in the bin (`fill_z` [m])."""
        hand_z = float(fk_hand(self.robot, q_place)[2, 3])
        hang_m = float(attached_hand_m[:, 2].max()) + self.config.attached_radius_m
        bottom_above_fill = hand_z - hang_m - fill_z
        return max(0.0, bottom_above_fill - self.config.release_height_m)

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

    def _place_q(self, lift_q, attached_hand_m, pick_scene: PickScene, scene) -> np.ndarray:
        """A collision-free hand-down configuration above the least-filled spot of the bin."""
        cfg = self.config
        bin_box, spot = pick_scene.bin_box, pick_scene.place_xy_m
        floor_z = bin_box.centre_m[2]
        hang_m = float(attached_hand_m[:, 2].max()) + cfg.attached_radius_m
        hand_z = max(
            floor_z + cfg.place_height_m,
            floor_z + bin_box.wall_height_m + cfg.place_clearance_m + hang_m,
        )
        x_lift = fk_hand(self.robot, lift_q)[:3, 0]
        yaw0 = float(np.arctan2(x_lift[1], x_lift[0]))
        seeds = [lift_q, *seeds_toward(self.robot, bin_box.centre_m)]
        tried = []
        for yaw in yaw0 + np.array([0.0, np.pi / 2, -np.pi / 2, np.pi]):
            c, s = np.cos(yaw), np.sin(yaw)
            T = np.eye(4)
            T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])  # z down
            T[:3, 3] = [spot[0], spot[1], hand_z]
            q = solve_ik_multi(self.robot, T, seeds)
            if q is not None and self.collision.is_valid(q, scene):
                return q
            tried.append("no IK" if q is None else self.collision.diagnose(q, scene))
        raise PlanningFailed(
            "deposition: no collision-free place pose above the bin",
            hand_z_m=round(hand_z, 3),
            tried=tried,
        )
