"""Ground-truth "behind" and "below" relations of a scene, for scoring extracted relations.

Privileged (bench side only, like the ORACLE): it reads the scene's true shapes and poses.

* a is truly behind b when b hides part of a from the scene camera: rendered alone, a covers
  pixels that b covers in the full scene (at least `min_hidden_px` of them).
* a is truly below b when b rests on a (`privileged.resting_on` on the true surfaces).

A pair that is truly "below" is not also counted as "behind": the dependency graph gives
below edges priority, so a below pair is scored only as below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.planner.policies.privileged import TrueSurfaces, resting_on
from services.robot import RobotModel
from services.sim.camera import Camera
from services.sim.scene import Scene
from services.sim.simulator import OBSERVE_Q, Simulator

Pair = tuple[int, int]  # (v1, v2): v1 behind / below v2


@dataclass(frozen=True)
class TruthConfig:
    """Render size and thresholds of the ground truth."""

    width_px: int = 640  # the pipeline camera's size: same pixels as perception sees
    height_px: int = 480
    # Pixels of a hidden by b before b counts as in front of a: a sliver of a few pixels
    # along a silhouette is rendering noise, not an occlusion a planner can act on.
    min_hidden_px: int = 20


@dataclass(frozen=True)
class TrueRelations:
    """The scene's true relations at the poses given.

    Attributes:
        behind: (a, b) with a behind b, below pairs left out.
        below: (a, b) with b resting on a.
    """

    behind: frozenset[Pair]
    below: frozenset[Pair]


def true_relations(
    scene: Scene,
    robot: RobotModel,
    poses: dict[int, np.ndarray] | None = None,
    config: TruthConfig | None = None,
) -> TrueRelations:
    """The true behind and below pairs of `scene` at `poses` (default: the scene file's).

    Renders on the calling thread (one scratch MuJoCo copy, closed before returning).
    """
    cfg = config or TruthConfig()
    poses = poses or {o.id: o.pose.matrix() for o in scene.objects}
    points, _ = TrueSurfaces(scene).clouds(poses)
    table_z = float(scene.table.center_m[2])
    below = frozenset((a, b) for a, bs in resting_on(points, table_z).items() for b in bs)
    sim = Simulator(scene, robot, cfg.width_px, cfg.height_px)
    sim.reset(OBSERVE_Q)
    camera = Camera(sim.model, [o.id for o in scene.objects], cfg.width_px, cfg.height_px)
    try:
        sim.place_objects(poses)
        full = camera.segmentation(sim.data)
        behind = set()
        for a in poses:
            sim.place_objects({a: poses[a]})
            alone = camera.segmentation(sim.data) == a
            ids, counts = np.unique(full[alone], return_counts=True)
            for b, n in zip(ids, counts, strict=True):
                if b not in (0, a) and n >= cfg.min_hidden_px and (a, int(b)) not in below:
                    behind.add((a, int(b)))
    finally:
        camera.close()
    return TrueRelations(frozenset(behind), below)


def precision_recall(predicted: set[Pair], truth: frozenset[Pair]) -> tuple[int, int, int]:
    """(true positives, predicted count, true count) of one relation."""
    return len(predicted & truth), len(predicted), len(truth)
