"""The dataset's pruning rules, applied with privileged geometry (true meshes and poses).

For a candidate target, the objects that would have to move to reveal it are the ones
*directly in front of it* (between it and the camera, within `lateral_m` left or right of the
line to the camera) that are *taller* than it. Each of them must have a collision-free,
IK-feasible grasp in the start state, or the scene is not solvable by removing occluders and
the target is pruned. A target the ORACLE can pick in fewer than `min_oracle_picks` picks
(trivial) or for which it finds no pick order is pruned too; the ORACLE counts a target as
reachable when it has a grasp and the camera sees at least half of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.grasp.planner import GraspPlanner
from services.planner.policies.oracle import OracleSearch
from services.planner.policies.privileged import true_grasps
from services.sim.scene import Scene
from services.sim.world import CAMERA_POS_M


@dataclass(frozen=True)
class PruningConfig:
    """Thresholds of the pruning rules."""

    lateral_m: float = 0.15  # "within 15 cm left or right" of the target-camera line [m]
    min_oracle_picks: int = 2  # scenes solvable in fewer picks are trivial


def occluding_neighbours(
    scene: Scene, tops_m: dict[int, float], lateral_m: float, camera_xy=CAMERA_POS_M[:2]
) -> list[int]:
    """Objects in front of the target (towards the camera), within `lateral_m` of the line
    from the target to the camera, and taller than it (top above the target's top).

    Args:
        scene: the scene; object positions are taken from its poses.
        tops_m: object id -> world z of its highest surface point [m].
        lateral_m: half-width of the band around the target-camera line [m].
        camera_xy: camera position in the table plane [m].
    """
    target = scene.target.object_id
    t_xy = np.asarray(scene.object(target).pose.position_m[:2])
    toward = np.asarray(camera_xy, float) - t_xy
    toward /= np.linalg.norm(toward)
    out = []
    for obj in scene.objects:
        if obj.id == target:
            continue
        d = np.asarray(obj.pose.position_m[:2]) - t_xy
        along, across = float(d @ toward), float(abs(d[0] * toward[1] - d[1] * toward[0]))
        if along > 0.0 and across <= lateral_m and tops_m[obj.id] > tops_m[target]:
            out.append(obj.id)
    return out


class ScenePruner:
    """The generator's target check (`generate_scene(accept=...)`) with the paper's rules.

    Args:
        planner: the pipeline's grasp planner.
        config: pruning thresholds.

    After a call, `last_order` holds the ORACLE's optimal pick order for the checked target
    (None when no order was searched or found); `pruned` collects "name: reason" of every
    target pruned since it was last cleared.
    """

    def __init__(self, planner: GraspPlanner | None = None, config: PruningConfig | None = None):
        self.planner = planner or GraspPlanner()
        self.config = config or PruningConfig()
        self.last_order: tuple[int, ...] | None = None
        self.pruned: list[str] = []

    def __call__(self, scene: Scene) -> str | None:
        """None to keep the scene's target, else why it is pruned."""
        why = self._check(scene)
        if why is not None:
            self.pruned.append(f"{scene.object(scene.target.object_id).name}: {why}")
        return why

    def _check(self, scene: Scene) -> str | None:
        self.last_order = None
        search = OracleSearch(scene, self.planner)
        try:
            return self._check_with(scene, search)
        finally:
            search.close()

    def _check_with(self, scene: Scene, search: OracleSearch) -> str | None:
        poses = search.initial_poses()
        points, _ = search.surfaces.clouds(poses)
        tops = {oid: float(p[:, 2].max()) for oid, p in points.items()}
        front = occluding_neighbours(scene, tops, self.config.lateral_m)
        if front:
            grasps = true_grasps(self.planner, search.surfaces, poses, search.table_z, only=front)
            stuck = [oid for oid in front if not grasps[oid].valid]
            if stuck:
                names = ", ".join(scene.object(oid).name for oid in stuck)
                return f"occluders without a collision-free IK-feasible grasp: {names}"
        order = search.order(poses)
        if order is None:
            return "the ORACLE finds no pick order"
        self.last_order = order
        if len(order) < self.config.min_oracle_picks:
            return f"trivial: {len(order)} pick(s)"
        return None
