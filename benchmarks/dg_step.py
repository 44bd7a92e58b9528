"""Per-step cost of DG-SELECT's geometry: occlusion-volume update, relations, decision.

For each scene, the simulator's handlers (in process, no bus) render the observe-pose frame;
then, each repeated and its median printed:

* volume: one `OcclusionGrid.integrate` of the frame into the episode's grid, plus its
  encoding to the wire message (`to_message`);
* boundaries: `mask_boundaries` over the label image (perception's share of the relations);
* relations: `extract_relations` of the SelectRequest (behind, below, blocked-by);
* decision: DG-SELECT's graph and choice (`decide`) on that request.

The grasp plan the request needs is computed once per scene and not timed here. Targets on a
2-core machine (issue 7): volume update under 50 ms at 1 cm, decision under 100 ms.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.dg_step [--scenes 5] [--repeats 10]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from protocol import messages as m
from services.grasp.service import GraspService
from services.perception.boundaries import mask_boundaries
from services.perception.occlusion import OcclusionGrid
from services.perception.service import PerceptionService
from services.planner.episode import EpisodeState
from services.planner.graph.relations import RelationConfig, extract_relations
from services.planner.policies.dg_select import decide
from services.planner.select_request import candidates_of, select_request
from services.sim.service import SimConfig, SimService

SCENES = Path(__file__).resolve().parents[1] / "data" / "scenes"


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=5, help="demo + the first N-1 dataset scenes")
    parser.add_argument("--repeats", type=int, default=10, help="timed repeats per stage")
    args = parser.parse_args()
    names = ["demo", *sorted(p.stem for p in SCENES.glob("clutter_*.json"))][: args.scenes]
    perception, grasp = PerceptionService(), GraspService()
    relations = RelationConfig()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    header = "scene objects boundaries edges voxels_occluded volume_ms boundaries_ms"
    print(f"{header} relations_ms decision_ms choice")
    rows = []
    for name in names:
        sim = SimService(SimConfig(scene=name))
        info = sim.episode_info(m.EpisodeInfoRequest())
        obs = sim.observe(m.ObserveRequest())
        scene = perception.perceive(
            m.PerceiveRequest(observation=obs, target_id=info.target_id, episode_id="")
        )
        plan = grasp.plan(m.GraspRequest(scene=scene, table_z_m=info.table_z_m, seed=0))
        request = m.EpisodeRequest(scene=name, policy="dg_select", seed=0, max_picks=10,
                                   episode_id="bench")  # fmt: skip
        state = EpisodeState(request=request, info=info)
        candidates = candidates_of(info, scene, plan, set())
        if not candidates:
            print(f"{name}: no candidate has a valid grasp; skipped")
            continue
        select = select_request(state, scene, plan, candidates)
        grid = OcclusionGrid(perception.volume)
        cam = obs.camera

        def update(grid=grid, obs=obs, cam=cam) -> None:
            grid.integrate(obs.depth_m, obs.segmentation, cam.K, cam.T_world_camera)
            grid.to_message()

        update()  # the first frame also caches the camera projection of the voxels
        volume_ms = _median_ms(update, args.repeats)
        boundaries_ms = _median_ms(
            lambda obs=obs, cam=cam: mask_boundaries(
                obs.depth_m, obs.segmentation, cam.K, cam.T_world_camera
            ),
            args.repeats,
        )
        relations_ms = _median_ms(
            lambda select=select, relations=relations: extract_relations(select, relations),
            args.repeats,
        )
        decision_ms = _median_ms(lambda select=select: decide(select), args.repeats)
        decision = decide(select)
        occluded = sum(1 for _ in scene.occlusion.occluded_set) if scene.occlusion else 0
        n_edges = len(extract_relations(select, relations))
        rows.append((volume_ms, boundaries_ms, relations_ms, decision_ms))
        print(
            f"{name} {len(scene.objects)} {len(scene.boundaries)} {n_edges} {occluded} "
            f"{volume_ms:.1f} {boundaries_ms:.1f} {relations_ms:.2f} {decision_ms:.2f} "
            f"{decision.object_id}"
        )
    if rows:
        cols = list(zip(*rows, strict=True))
        print(
            "median over scenes: "
            f"volume {statistics.median(cols[0]):.1f} ms, "
            f"boundaries {statistics.median(cols[1]):.1f} ms, "
            f"relations {statistics.median(cols[2]):.2f} ms, "
            f"decision {statistics.median(cols[3]):.2f} ms"
        )


if __name__ == "__main__":
    main()
