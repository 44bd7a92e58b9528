"""Motion planning as a service: pick plans (four motions) and plain joint moves."""

from __future__ import annotations

import typing

import numpy as np

from protocol import keys as K
from protocol import messages as m
from services.common.service import Endpoint, Service
from services.motion.occluded import OccludedSpace
from services.motion.pick import PickConfig, PickPlanner, Segment
from services.motion.scene import Grasp
from services.robot import load_robot

BIN_CONTENTS = -1  # the obstacle cloud of what perception saw in the bin (no object's id)


def _points(scene: m.SceneState) -> dict[int, np.ndarray]:
    """Every object's points, and what perception saw in the bin (an obstacle, and what
    the deposit places beside, like the objects' points over the bin)."""
    points = {o.object_id: o.points_world.astype(float) for o in scene.objects}
    if scene.bin_contents_world is not None and len(scene.bin_contents_world):
        points[BIN_CONTENTS] = scene.bin_contents_world.astype(float)
    return points


def _bin(b: m.BinSpec) -> tuple:
    return (np.asarray(b.center_m, float), np.asarray(b.inner_size_m, float), b.wall_height_m)


def _segment(s: Segment) -> m.TrajectorySegment:
    return m.TrajectorySegment(
        name=typing.cast(m.SegmentName, s.name),
        times_s=np.asarray(s.times_s, float),
        q_rad=np.asarray(s.q_rad, float),
        gripper_after=typing.cast(m.GripperCommand, s.gripper_after),
        planning_s=float(s.planning_time_s),
    )


class MotionService(Service):
    """Wraps `PickPlanner` for the bus."""

    name = K.MOTION

    def __init__(self, config: PickConfig | None = None, instance: str = "0") -> None:
        super().__init__(instance)
        self.planner = PickPlanner(load_robot(), config or PickConfig())

    def endpoints(self) -> list[Endpoint]:
        return [
            Endpoint(K.MOTION_PICK, m.PickRequest, self.pick),
            Endpoint(K.MOTION_MOVE, m.MoveRequest, self.move),
        ]

    def pick(self, request: m.PickRequest) -> m.PickPlan:
        """Approach, grasp, extraction and deposition for the first grasp that allows all."""
        grasps: list[Grasp] = [
            (g.T_world_hand, g.q_rad, g.q_pregrasp_rad, g.width_m) for g in request.grasps
        ]
        plan = self.planner.plan(
            request.start_q_rad,
            grasps,
            request.object_id,
            _points(request.scene),
            request.table_z_m,
            _bin(request.bin),
            OccludedSpace.of(request.scene.occlusion, request.object_id),
        )
        return m.PickPlan(
            object_id=plan.object_id,
            grasp_index=plan.grasp_index,
            segments=[_segment(s) for s in plan.segments],
            failures=list(plan.failed_grasps),
            elapsed_s=plan.planning_time_s,
        )

    def move(self, request: m.MoveRequest) -> m.MovePlan:
        """A collision-free joint motion to the goal configuration."""
        seg = self.planner.plan_to(
            request.start_q_rad,
            request.goal_q_rad,
            _points(request.scene),
            table_z=request.table_z_m,
            bin=_bin(request.bin),
        )
        return m.MovePlan(segment=_segment(seg))
