"""Grasp planning on the demo scene's single-view clouds: per-object outcome and planning time.

Renders `data/scenes/demo.json` from the fixed camera at the observe pose, extracts one cloud
per visible object (`services.perception.pointcloud`), plans grasps for all of them and prints
a table: points, candidates, valid grasps, status counts, blocked-by weights and the best
grasp. `--remove 2 3` drops objects from the scene first (e.g. to uncover the target).

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.grasp_demo_scene [--remove 2 3]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from services.grasp.planner import GraspPlanner, ObjectGrasps
from services.perception.pointcloud import CloudConfig, object_clouds
from services.robot import load_robot
from services.sim.scene import load_scene
from services.sim.simulator import OBSERVE_Q, Simulator

DEMO = Path(__file__).resolve().parents[1] / "data" / "scenes" / "demo.json"


def _best(grasps: ObjectGrasps) -> str:
    """Kind, closing axis and width of the best valid grasp, or '-'."""
    if not grasps.valid:
        return "-"
    g = grasps.valid[0]
    approach, closing = g.T_world_hand[:3, 2], g.T_world_hand[:3, 1]
    tilt_deg = float(np.degrees(np.arccos(np.clip(-approach[2], -1.0, 1.0))))
    kind = "side" if tilt_deg > 60.0 else f"top {tilt_deg:2.0f}deg"
    axis = "xyz"[int(np.argmax(np.abs(closing)))]
    return f"{kind}, closes along {axis}, {100 * g.candidate.width_m:.1f} cm"


def main(scene_path: Path, remove: list[int], seed: int, repeats: int) -> None:
    """Render, extract clouds, plan `repeats` times and print the table and timings."""
    scene = load_scene(scene_path)
    if remove:
        kept = tuple(o for o in scene.objects if o.id not in set(remove))
        scene = dataclasses.replace(scene, objects=kept)
    robot = load_robot()
    sim = Simulator(scene, robot)
    sim.reset(OBSERVE_Q)
    frame = sim.render()
    clouds = object_clouds(
        frame.depth_m, frame.segmentation, frame.K, frame.T_world_camera, CloudConfig()
    )
    points = {c.object_id: c.points_world.astype(float) for c in clouds}
    normals = {c.object_id: c.normals_world.astype(float) for c in clouds}
    planner = GraspPlanner(robot=robot)
    times_s, result = [], {}
    for _ in range(repeats):
        start = time.perf_counter()
        result = planner.plan(points, normals, 0.0, seed=seed)
        times_s.append(time.perf_counter() - start)
    names = {o.id: o.name for o in scene.objects}
    hidden = sorted(set(names) - set(points))
    print(f"scene {scene.name}, removed {sorted(remove)}, hidden {hidden}")
    print(f"{'id':>3} {'name':<18} {'pts':>5} {'cand':>5} {'valid':>5}  statuses / blocked by")
    for oid, g in result.items():
        counts = {k: v for k, v in g.status_counts.items() if v}
        blocked = {k: round(v, 2) for k, v in g.blocked_by.items()}
        print(
            f"{oid:>3} {names[oid]:<18} {len(points[oid]):>5} {g.n_candidates:>5} "
            f"{counts.get('valid', 0):>5}  {counts} / {blocked}"
        )
        print(f"{'':>29}best: {_best(g)}")
    print(f"plan time: first {times_s[0]:.3f} s, median {float(np.median(times_s)):.3f} s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=Path, default=DEMO, help="scene file (torc.scene/1)")
    parser.add_argument("--remove", type=int, nargs="*", default=[], help="object ids to drop")
    parser.add_argument("--seed", type=int, default=0, help="planner seed")
    parser.add_argument("--repeats", type=int, default=3, help="planning runs to time")
    args = parser.parse_args()
    main(args.scene, args.remove, args.seed, args.repeats)
