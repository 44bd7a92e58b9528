"""Episodes per minute of one `torc bench` over cells on one host, then on two.

Two network namespaces joined by a veth pair stand for two hosts (needs root and ``ip
netns``): the first runs a bare `torc router` and `torc cell`, the second `torc cell`
connected over the link; `torc bench --connect --cells 0` runs on the first. Round 1 starts
``--cells-per-host`` cells on the first host only, round 2 the same number on each host;
both rounds run the same RANDOM episodes (same scenes, trials, seeds) into fresh folders.
It prints each round's cells, episodes, wall time and episodes per minute, the ratio, and
the load average. On one machine both "hosts" share its cores: the ratio then measures
what the split costs or gains there, not what a second machine adds.

Run: ``.venv/bin/python -m benchmarks.scale_out [--cells-per-host 1] [--trials 2]
[--scenes 2] [--max-picks 2]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from services.bench.records import load_records
from services.bench.runner import find_scenes
from tests.bench.test_scale_out import LEAN
from tests.security.netns import Link, netns_reason, run_in, start_in, stop, wait_for

PORT = 7447
CELL_UP_S = 400.0  # a host's cells up [s]
ROUND_S = 3600.0  # one round's benchmark [s]


def load() -> str:
    return f"{os.getloadavg()[0]:.2f}"


def one_round(link: Link, hosts: int, args: argparse.Namespace, work: Path) -> tuple[int, float]:
    """Run the benchmark over `hosts` hosts' cells; (episodes recorded, wall time [s])."""
    router = f"tcp/{link.robot_ip}:{PORT}"
    common = ["--connect", router, "--scenes", str(work / "scenes"),
              "--manifest", str(work / "lean.toml")]  # fmt: skip
    procs: list[subprocess.Popen] = []
    try:
        argv = ["services.launch.cli", "router", "--listen", f"tcp/0.0.0.0:{PORT}"]
        procs.append(start_in(link.robot, argv, work / "router.log"))
        wait_for(procs[-1], work / "router.log", "listening", 60.0)
        for k, netns in enumerate([link.robot, link.gpu][:hosts]):
            log = work / f"cell{hosts}-{k}.log"
            argv = ["services.launch.cli", "cell", *common, "--prefix", f"host{k}",
                    "--cells", str(args.cells_per_host),
                    "--log-dir", str(work / f"logs{hosts}-{k}")]  # fmt: skip
            procs.append(start_in(netns, argv, log))
        for k, proc in enumerate(procs[1:]):
            wait_for(proc, work / f"cell{hosts}-{k}.log", "announced", CELL_UP_S)
        out = work / f"run{hosts}"
        argv = ["services.launch.cli", "bench", *common, "--cells", "0", "--policies",
                "random", "--trials", str(args.trials), "--max-picks", str(args.max_picks),
                "--out", str(out)]  # fmt: skip
        t0 = time.monotonic()
        done = run_in(link.robot, argv, ROUND_S)
        wall = time.monotonic() - t0
        if done.returncode != 0:
            sys.exit(f"round with {hosts} host(s) failed:\n{done.stdout[-3000:]}{done.stderr}")
        return len(load_records(out / "episodes.jsonl")), wall
    finally:
        stop(procs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells-per-host", type=int, default=1, help="cells per host")
    parser.add_argument("--trials", type=int, default=2, help="trials per scene")
    parser.add_argument("--scenes", type=int, default=2, help="the first N dataset scenes")
    parser.add_argument("--max-picks", type=int, default=2, help="pick budget per episode")
    args = parser.parse_args()
    reason = netns_reason()
    if reason:
        sys.exit(f"cannot run: {reason}")
    work = Path(tempfile.mkdtemp(prefix="torc-scale-"))
    (work / "scenes").mkdir()
    for path in find_scenes(None, args.scenes):
        shutil.copy(path, work / "scenes" / path.name)
    (work / "lean.toml").write_text(LEAN)
    link = Link.of("b", 216)
    link.make()
    print(f"load average at start: {load()} on {os.cpu_count()} cores; work folder {work}")
    rows = []
    try:
        for hosts in (1, 2):
            episodes, wall = one_round(link, hosts, args, work)
            rows.append((hosts, episodes, wall))
            print(f"{hosts} host(s) x {args.cells_per_host} cell(s): {episodes} episodes in "
                  f"{wall:.0f} s = {60 * episodes / wall:.2f} episodes/min (load {load()})",
                  flush=True)  # fmt: skip
    finally:
        link.delete()
    (_, e1, w1), (_, e2, w2) = rows
    print(f"ratio 2 hosts / 1 host, episodes per minute: {(e2 / w2) / (e1 / w1):.2f}")
    print(f"load average at end: {load()}")


if __name__ == "__main__":
    main()
