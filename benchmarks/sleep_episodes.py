"""Episodes with and without the simulator's sleeping bodies: success, picks and drops.

Runs RANDOM episodes in one process (`LocalCell`: every service here, requests still
encoded and decoded) for seeds `--first-seed` ... on one scene, with `--sleep on` or
`off`, and prints each episode's outcome and a summary. Run the two settings side by side
(one per core) to compare what the physics decides with and without sleeping.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.sleep_episodes --sleep on --seeds 20``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from protocol import messages as m
from services.grasp.service import GraspService
from services.motion.service import MotionService
from services.perception.service import PerceptionService
from services.planner.local_cell import LocalCell
from services.planner.policies.random import RandomPolicy
from services.sim.service import SimConfig, SimService


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sleep", choices=("on", "off"), required=True, help="sleeping bodies")
    parser.add_argument("--scene", default="demo", help="scene name (default demo)")
    parser.add_argument("--seeds", type=int, default=20, help="episodes (default 20)")
    parser.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--max-picks", type=int, default=10, help="pick budget (default 10)")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    sim = SimService(SimConfig(scene=args.scene, sleep=args.sleep == "on"))
    cell = LocalCell("local", [sim, PerceptionService(), GraspService(), MotionService(),
                               RandomPolicy()])  # fmt: skip
    executive = cell.executive()
    results = []
    t0 = time.perf_counter()
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        request = m.EpisodeRequest(
            scene=args.scene, policy="random", seed=seed, max_picks=args.max_picks,
            episode_id=f"sleep-{args.sleep}-{seed}",
        )  # fmt: skip
        r = executive.run(request)
        results.append(r)
        print(f"seed {seed}: {'success' if r.success else 'failure'} ({r.reason}), picks "
              f"{r.picks}, drops {r.drops}" + ("" if r.success else f" - {r.detail}"),
              flush=True)  # fmt: skip
    wins = [r for r in results if r.success]
    print(f"sleep {args.sleep}, scene {args.scene}: success {len(wins)}/{len(results)}; picks "
          f"per success {statistics.mean([r.picks for r in wins] or [0]):.2f}; drops "
          f"{sum(r.drops for r in results)}; {time.perf_counter() - t0:.0f} s")  # fmt: skip


if __name__ == "__main__":
    main()
