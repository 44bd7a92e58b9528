"""Demo episodes over several seeds, each service in its own process.

Prints, per seed: success, picks, non-target drops, wall time; then the mean time per
step and per service. Run: ``.venv/bin/python -m benchmarks.demo_episodes --seeds 5``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
from collections import defaultdict
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.launch.demo import free_port
from services.launch.manifest import DEFAULT_MANIFEST
from services.launch.supervisor import Supervisor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="episodes, seeds 0..N-1")
    parser.add_argument("--scene", default="demo", help="scene name (default demo)")
    parser.add_argument("--policy", default="random", help="selection policy")
    parser.add_argument("--max-picks", type=int, default=10, help="pick budget")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    ns = "bench"
    keys = K.Keys(ns)
    results: list[m.EpisodeResult] = []
    logs = Path(tempfile.mkdtemp(prefix="torc-bench-"))
    with (
        Router(free_port()) as router,
        Supervisor(DEFAULT_MANIFEST, router.endpoint, ns, log_dir=logs) as sup,
    ):
        sup.wait_ready(120.0)
        with Bus.connect(router.endpoint, "bench") as bus:
            for seed in range(args.seeds):
                r = bus.call(
                    keys.endpoint(K.PLANNER, K.PLANNER_RUN),
                    m.EpisodeRequest(scene=args.scene, policy=args.policy, seed=seed,
                                     max_picks=args.max_picks, episode_id=f"b{seed}"),
                    m.EpisodeResult,
                    1800.0,
                )  # fmt: skip
                results.append(r)
                print(
                    f"seed {seed}: {'success' if r.success else 'failure'} ({r.reason}), "
                    f"picks {r.picks}, drops {r.drops}, {r.total_s:.1f} s"
                    + ("" if r.success else f" - {r.detail}"),
                    flush=True,
                )
    steps = [s for r in results for s in r.steps]
    per_service: dict[str, list[float]] = defaultdict(list)
    for s in steps:
        for name, t in s.service_s.items():
            per_service[name].append(t)
    n_ok = sum(r.success for r in results)
    print(f"success {n_ok}/{len(results)}; picks per success "
          f"{statistics.mean([r.picks for r in results if r.success] or [0]):.1f}; "
          f"episode {statistics.mean(r.total_s for r in results):.1f} s; "
          f"step {statistics.mean(s.step_s for s in steps):.2f} s over {len(steps)} steps;"
          f" service logs in {logs}")  # fmt: skip
    print("mean time per step and service: " + ", ".join(
        f"{k} {statistics.mean(v):.2f} s" for k, v in sorted(per_service.items())))  # fmt: skip


if __name__ == "__main__":
    main()
