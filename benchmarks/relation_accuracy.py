"""How good the extracted "behind" and "below" relations are, against the simulator's truth.

For each dataset scene at its start state: perception's mask boundaries (ground-truth
segmentation, rendered depth) give DG-SELECT's behind and below relations
(`services.planner.graph.relations.surface_relations`); the truth comes from privileged
renders and true surfaces (`services.bench.relation_truth`). Printed per scene and pooled:
precision and recall of each relation. A bench-side check only: no policy sees the truth.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.relation_accuracy [--limit N]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from protocol import messages as m
from services.bench.relation_truth import precision_recall, true_relations
from services.perception.service import PerceptionService
from services.planner.graph.relations import RelationConfig, surface_relations
from services.robot import load_robot
from services.sim.scene import load_scene
from services.sim.service import SimConfig, SimService

SCENES = Path(__file__).resolve().parents[1] / "data" / "scenes"


def _ratio(hit: int, total: int) -> str:
    return f"{hit / total:.2f}" if total else "  - "


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=None, help="only the first N scenes")
    parser.add_argument("--scenes", type=Path, default=SCENES, help="folder of clutter_*.json")
    args = parser.parse_args()
    paths = sorted(args.scenes.glob("clutter_*.json"))[: args.limit]
    robot, perception, config = load_robot(), PerceptionService(), RelationConfig()
    print(f"load average {os.getloadavg()[0]:.2f}; {len(paths)} scenes; {config}")
    print("scene  behind tp/pred/true  below tp/pred/true")
    totals = {"behind": [0, 0, 0], "below": [0, 0, 0]}
    for path in paths:
        scene = load_scene(path)
        truth = true_relations(scene, robot)
        sim = SimService(SimConfig(scene=str(path)))
        obs = sim.observe(m.ObserveRequest())
        state = perception.perceive(
            m.PerceiveRequest(observation=obs, target_id=scene.target.object_id)
        )
        found = surface_relations(state.boundaries, config)
        line = [scene.name]
        for kind, true_pairs in (("behind", truth.behind), ("below", truth.below)):
            predicted = {(r.v1, r.v2) for r in found if r.kind == kind}
            counts = precision_recall(predicted, true_pairs)
            totals[kind] = [t + c for t, c in zip(totals[kind], counts, strict=True)]
            line.append("/".join(str(c) for c in counts))
        print("  ".join(line))
    for kind, (tp, pred, true) in totals.items():
        print(
            f"{kind}: precision {_ratio(tp, pred)} ({tp}/{pred}), "
            f"recall {_ratio(tp, true)} ({tp}/{true})"
        )


if __name__ == "__main__":
    main()
