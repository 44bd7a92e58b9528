"""How often the classical grounding names the right segment, against the simulator's truth.

For each dataset scene at its start state (the sim service's first observation), every
object that is seen (at least `SEEN_MIN_PIXELS` pixels) is described the way the dataset
describes its targets ("the <small|large> <colour> <kind>", from the scene file's shape and
name) and grounded (`services.perception.grounding.ground`) among the segments of the
frame: the simulator's segmentation, and the classical segmentation
(`segment_classical`, table height known). A query is right when the chosen segment is the
object (for classical segments: the object most of its pixels belong to), or another object
with the same description; "not visible" answers are counted apart. The scene's own
target, hidden at the start in most scenes, is also grounded: the right answer there is
"not visible" when it is not seen. A bench-side check only: no policy sees the truth.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.grounding_accuracy [--limit N]``
(``--scenes data/unfiltered``: the split the thresholds are chosen on).
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter
from pathlib import Path

import numpy as np

from protocol import messages as m
from services.common.visibility import SEEN_MIN_PIXELS
from services.perception.grounding import boxiness, ground
from services.perception.pointcloud import CloudConfig, object_clouds
from services.perception.segment_classical import segment
from services.sim.generator_layout import size_word
from services.sim.scene import load_scene
from services.sim.service import SimConfig, SimService

SCENES = Path(__file__).resolve().parents[1] / "data" / "scenes"


def features(obs: m.Observation, labels: np.ndarray) -> tuple[dict, dict]:
    """Segment id -> largest axis-aligned extent of its world points [m], and -> boxiness."""
    clouds = object_clouds(obs.depth_m, labels, obs.camera.K, obs.camera.T_world_camera,
                           CloudConfig())  # fmt: skip
    kept = [c for c in clouds if len(c.points_world) > 1]
    return (
        {c.object_id: float(np.ptp(c.points_world, axis=0).max()) for c in kept},
        {c.object_id: boxiness(c.normals_world) for c in kept},
    )


def majority(labels: np.ndarray, truth: np.ndarray, segment_id: int) -> int:
    """The true object most pixels of `segment_id` show (0 = none)."""
    ids, counts = np.unique(truth[labels == segment_id], return_counts=True)
    return int(ids[np.argmax(counts)]) if len(ids) else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit", type=int, default=None, help="only the first N scenes")
    parser.add_argument("--scenes", type=Path, default=SCENES, help="folder of clutter_*.json")
    args = parser.parse_args()
    paths = sorted(args.scenes.glob("clutter_*.json"))[: args.limit]
    print(f"load average {os.getloadavg()[0]:.2f}; {len(paths)} scenes")
    tallies = {"ground truth": Counter(), "classical": Counter()}
    times: list[float] = []
    for path in paths:
        scene = load_scene(path)
        words = {o.id: f"the {size_word(o.shape)} {o.name.split('_')[0]} {o.shape.kind}"
                 for o in scene.objects}  # fmt: skip
        sim = SimService(SimConfig(scene=str(path)))
        obs = sim.observe(m.ObserveRequest())
        info = sim.episode_info(m.EpisodeInfoRequest())
        sim.close()
        truth = obs.segmentation
        ids, counts = np.unique(truth[truth > 0], return_counts=True)
        seen = {int(i) for i, n in zip(ids, counts, strict=True) if n >= SEEN_MIN_PIXELS}
        classical = segment(obs.rgb, obs.depth_m, obs.camera.K, obs.camera.T_world_camera,
                            info.table_z_m)  # fmt: skip
        for name, labels in (("ground truth", truth), ("classical", classical)):
            tally, (ext, boxy) = tallies[name], features(obs, labels)
            queries = [(i, words[i]) for i in sorted(seen)]
            queries.append((info.target_id if info.target_id in seen else 0,
                            info.target_description))  # fmt: skip
            for k, (want, text) in enumerate(queries):
                t0 = time.perf_counter()
                got = ground(text, obs.rgb, labels, ext, boxy).object_id
                times.append(time.perf_counter() - t0)
                if name == "classical" and got:
                    got = majority(labels, truth, got)
                kind = "target" if k == len(queries) - 1 else "object"
                if want == 0:
                    tally[f"{kind} hidden: said not visible" if got == 0 else
                          f"{kind} hidden: named another"] += 1  # fmt: skip
                elif got == 0:
                    tally[f"{kind} seen: said not visible"] += 1
                else:
                    right = got == want or words.get(got) == text
                    tally[f"{kind} seen: {'right' if right else 'wrong'}"] += 1
    for name, tally in tallies.items():
        seen_total = sum(n for k, n in tally.items() if k.startswith("object seen"))
        right = tally["object seen: right"]
        print(f"{name} segments: {right}/{seen_total} seen objects named right "
              f"({100 * right / max(seen_total, 1):.1f}%)")  # fmt: skip
        for key in sorted(tally):
            print(f"  {key}: {tally[key]}")
    t = np.asarray(times) * 1000
    print(f"time per query median {np.median(t):.1f} ms, p90 {np.percentile(t, 90):.1f} ms")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
