"""Profile one episode of one cell in this process: where a step's time goes.

Runs the episode over `services.planner.local_cell.LocalCell` (every service in this
process, requests still encoded and decoded) under cProfile, then prints the executive's
per-service seconds per step and the top functions by own time and by cumulative time.
The raw profile is written to `out/profile/<scene>-<policy>-<seed>.prof` (outside git)
for snakeviz or `python -m pstats`. `--record DIR` also keeps every request and reply as
encoded bytes, in call order, for `benchmarks.replay_requests` (a service's speed and
answers on exactly these inputs, before and after a change) and `benchmarks.bytes_per_step`;
`--compress` encodes them as services started with `--compress` do.

`--segmentation classical` and `--perturb-mm 3 --perturb-deg 3` reproduce one episode of a
`torc bench` run with those flags (give the episode's seed from its JSONL record).

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.profile_episode --scene clutter_0000``.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from protocol import codec
from protocol import messages as m
from services.common.service import Service
from services.grasp.service import GraspService
from services.motion.service import MotionService
from services.perception.segmentation import Segmenter
from services.perception.service import PerceptionService
from services.planner.local_cell import LocalCell
from services.planner.policies.dg_select import DgSelectPolicy
from services.planner.policies.oracle import OraclePolicy
from services.planner.policies.random import RandomPolicy
from services.sim.perturb import PerturbConfig
from services.sim.service import SimConfig, SimService

POLICIES = {
    "random": RandomPolicy,
    "dg_select": DgSelectPolicy,
    "oracle": lambda: OraclePolicy("local"),  # calls the sim: connected to the cell below
}


class RecordingCell(LocalCell):
    """A local cell that writes each call's encoded request and reply to `out_dir`."""

    def __init__(
        self, out_dir: Path, ns: str, services: list[Service], compress: bool = False
    ) -> None:
        super().__init__(ns, services, compress)
        self.out_dir = out_dir
        self.n = 0

    def call_with_epoch(
        self, key: str, request: Any, reply_type: type, timeout_s: float
    ) -> tuple[Any, str]:
        """The executive's call path (`call` goes through it too), recorded."""
        reply, epoch = super().call_with_epoch(key, request, reply_type, timeout_s)
        name = f"{self.n:04d}-{key.rsplit('/', 2)[-2]}-{key.rsplit('/', 1)[-1]}"
        (self.out_dir / f"{name}.req").write_bytes(codec.encode(request, self.compress_min))
        (self.out_dir / f"{name}.rep").write_bytes(codec.encode(reply, self.compress_min))
        self.n += 1
        return reply, epoch


def _services(args: argparse.Namespace) -> list[Service]:
    perturb = PerturbConfig(shift_m=args.perturb_mm / 1000.0, yaw_deg=args.perturb_deg)
    return [
        SimService(SimConfig(scene=args.scene, perturb=perturb)),
        PerceptionService(segmenter=Segmenter(args.segmentation)),
        GraspService(),
        MotionService(),
        POLICIES[args.policy](),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="demo", help="scene name (default demo)")
    parser.add_argument("--policy", default="random", choices=sorted(POLICIES))
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument("--max-picks", type=int, default=10, help="pick budget (default 10)")
    parser.add_argument("--top", type=int, default=25, help="functions listed (default 25)")
    parser.add_argument("--record", type=Path, help="also write requests and replies here")
    parser.add_argument(
        "--segmentation", default="gt", choices=("gt", "classical"), help="default gt"
    )
    parser.add_argument(
        "--perturb-mm", type=float, default=0.0, help="per-trial shift half-range (default 0)"
    )
    parser.add_argument(
        "--perturb-deg", type=float, default=0.0, help="per-trial yaw half-range (default 0)"
    )
    parser.add_argument(
        "--compress",
        action="store_true",
        help="encode every call as a --compress service's bus does (large arrays "
        "Zstandard-compressed both ways), so --record holds those bytes",
    )
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    services = _services(args)
    if args.record:
        args.record.mkdir(parents=True, exist_ok=True)
        cell: LocalCell = RecordingCell(args.record, "local", services, args.compress)
    else:
        cell = LocalCell("local", services, args.compress)
    for service in services:
        service.on_connect(cell)
    executive = cell.executive()
    request = m.EpisodeRequest(
        scene=args.scene, policy=args.policy, seed=args.seed, max_picks=args.max_picks,
        episode_id="profile",
    )  # fmt: skip
    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    result = executive.run(request)
    profiler.disable()
    wall = time.perf_counter() - t0
    n = max(len(result.steps), 1)
    print(f"{args.scene} {args.policy} seed {args.seed}: success={result.success} "
          f"picks={result.picks} steps={len(result.steps)} wall {wall:.1f} s "
          f"({wall / n:.2f} s/step, under cProfile)")  # fmt: skip
    per_service: dict[str, float] = defaultdict(float)
    for step in result.steps:
        for service, seconds in step.service_s.items():
            per_service[service] += seconds
    ranked = sorted(per_service.items(), key=lambda kv: -kv[1])
    print("seconds per step by service: " + ", ".join(f"{k} {v / n:.2f}" for k, v in ranked))
    out = Path("out/profile")
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{args.scene}-{args.policy}-{args.seed}.prof"
    profiler.dump_stats(str(path))
    stats = pstats.Stats(profiler)
    stats.strip_dirs()
    for order in ("tottime", "cumulative"):
        print(f"\n--- top {args.top} by {order} ---")
        stats.sort_stats(order).print_stats(args.top)
    print(f"profile written to {path}")


if __name__ == "__main__":
    main()
