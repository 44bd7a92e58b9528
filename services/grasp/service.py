"""Grasp planning as a service: scene state in, validated grasps + blocked-by relations out."""

from __future__ import annotations

import time

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.errors import InvalidRequest
from services.common.service import Endpoint, Service
from services.grasp.planner import GraspPlanner, GraspPlannerConfig
from services.grasp.pool import PlannerPool


class GraspService(Service):
    """Wraps `GraspPlanner` for the bus."""

    name = K.GRASP

    def __init__(
        self,
        config: GraspPlannerConfig | None = None,
        instance: str = "0",
        processes: int = 1,
    ) -> None:
        """`processes` > 1 plans a request's objects across that many worker processes
        (`pool.py`): the same answers, sooner where cores are free."""
        super().__init__(instance)
        self.planner = GraspPlanner(config or GraspPlannerConfig())
        self.pool = PlannerPool(self.planner.config, processes) if processes > 1 else None

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.GRASP_PLAN, m.GraspRequest, self.plan)]

    def plan(self, request: m.GraspRequest) -> m.GraspPlan:
        """Candidates, validation and blocked-by relations for every visible object.

        The scene's occlusion volume (when perception kept one) makes other objects'
        occlusion regions obstacles of the hand and the arm; blocked-by relations are
        reported only for objects with no valid grasp.

        Raises:
            InvalidRequest: a negative seed (sampling takes seeds >= 0), or an object
                segment with no points or with normals that do not pair with its points.
        """
        if request.seed < 0:
            raise InvalidRequest(f"seed must be >= 0, got {request.seed}", field="seed")
        for i, o in enumerate(request.scene.objects):
            where = f"scene.objects[{i}]"
            if len(o.points_world) == 0:
                raise InvalidRequest(
                    f"object {o.object_id} has no points (perception sends only objects it "
                    "saw)", field=f"{where}.points_world", object_id=o.object_id,
                )  # fmt: skip
            if o.normals_world.shape != o.points_world.shape:
                raise InvalidRequest(
                    f"{len(o.normals_world)} normals for {len(o.points_world)} points",
                    field=f"{where}.normals_world", object_id=o.object_id,
                )  # fmt: skip
        t0 = time.perf_counter()
        points = {o.object_id: o.points_world.astype(float) for o in request.scene.objects}
        normals = {o.object_id: o.normals_world.astype(float) for o in request.scene.objects}
        planner = self.pool or self.planner
        result = planner.plan(
            points, normals, request.table_z_m, request.seed, occlusion=request.scene.occlusion
        )
        objects = []
        for oid in sorted(result):
            og = result[oid]
            grasps = [
                m.Grasp(
                    T_world_hand=np.asarray(g.T_world_hand, dtype=float),
                    width_m=float(g.candidate.width_m),
                    score=float(g.candidate.score),
                    q_rad=np.asarray(g.q_grasp_rad, dtype=float),
                    q_pregrasp_rad=np.asarray(g.q_pregrasp_rad, dtype=float),
                )
                for g in og.valid
            ]
            objects.append(
                m.ObjectGrasps(
                    object_id=int(oid),
                    grasps=grasps,
                    n_candidates=int(og.n_candidates),
                    rejected={k: int(v) for k, v in og.status_counts.items() if k != "valid" and v},
                    blocked_by={int(k): float(v) for k, v in og.blocked_by.items()},
                )
            )
        return m.GraspPlan(objects=objects, elapsed_s=time.perf_counter() - t0)

    def health_detail(self) -> dict[str, str]:
        return {"processes": str(self.pool.processes if self.pool else 1)}

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
