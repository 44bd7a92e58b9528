"""Demo episodes over several seeds, each service in its own process.

Prints, per seed: success, picks, non-target drops, wall time; then the mean time per
step and per service, and each service's resident memory after the first and after the
last episode (with `--seeds 100` the two should be within 10 %), with the services' memory
every `--memory-every` episodes, and the leak check (`leak_check`): growth that levels off
is warm-up (a cache or the heap filling); growth that goes on over the second half of the
episodes is a leak.
Run: ``.venv/bin/python -m benchmarks.demo_episodes --seeds 5``.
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
from services.launch.supervisor import Supervisor, sigterm_exits


def resident_mb(pids: dict[str, int]) -> dict[str, float]:
    """Private resident memory [MB] of each live process: RssAnon + RssFile from /proc.

    Zenoh's shared-memory pools (RssShmem, 16 MiB per session and per peer it maps) are
    left out: their pages fill as the pools' rings are first used, in every process that
    maps them, which reads as growth of each service without being its memory.
    A service's figure includes the processes it started (the grasp service's workers).
    """
    children = _children_by_parent()
    out = {}
    for name, pid in pids.items():
        kb = [_private_kb(p) for p in _descendants(pid, children)]
        if kb[0] is not None:  # the service itself is alive
            out[name] = sum(k for k in kb if k is not None) / 1024
    return out


def _private_kb(pid: int) -> int | None:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return sum(int(fields.get(k, "0 kB").split()[0]) for k in ("RssAnon", "RssFile"))


def _children_by_parent() -> dict[int, list[int]]:
    out: dict[int, list[int]] = defaultdict(list)
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            out[ppid].append(int(entry.name))
    return out


def _descendants(pid: int, children: dict[int, list[int]]) -> list[int]:
    """`pid` first, then every process below it."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def print_memory(first: dict[str, float], last: dict[str, float], n: int) -> None:
    """One line per service: RSS after episode 1 and after episode `n`, and the change."""
    print(f"private resident memory (RssAnon + RssFile) [MB] after episode 1 -> {n}:")
    for name in sorted(first):
        if name in last:
            change = 100.0 * (last[name] - first[name]) / max(first[name], 1e-9)
            print(f"  {name:<24}{first[name]:8.0f} -> {last[name]:8.0f}  ({change:+.1f} %)")
    print(f"  {'cell total':<24}{sum(first.values()):8.0f} -> {sum(last.values()):8.0f}")


LIMIT_PCT = 10.0  # the goal: after the last episode within this much of after the first
STILL_GROWING_PCT = 2.0  # growth over the second half of the episodes that reads as a leak


def leak_check(after: list[dict[str, float]]) -> list[str]:
    """The leak check's lines from each episode's memory per service [MB] (`after[k]`:
    after episode k + 1): which services end above `LIMIT_PCT` of their first figure, and
    which still grew by more than `STILL_GROWING_PCT` from the middle episode to the last.
    """
    if len(after) < 2:
        return ["leak check: needs 2 episodes or more"]
    first, middle, last = after[0], after[(len(after) - 1) // 2], after[-1]

    def growth(a: dict[str, float], name: str) -> float:
        return 100.0 * (last[name] - a[name]) / max(a[name], 1e-9)

    names = sorted(set(first) & set(middle) & set(last))
    over = [n for n in names if growth(first, n) > LIMIT_PCT]
    growing = [n for n in names if growth(middle, n) > STILL_GROWING_PCT]
    k_mid = (len(after) - 1) // 2 + 1
    top = max(names, key=lambda n: growth(middle, n), default="")
    lines = [
        f"leak check, episodes 1 -> {len(after)}: "
        + (
            f"above {LIMIT_PCT:g} %: " + ", ".join(f"{n} ({growth(first, n):+.1f} %)" for n in over)
            if over
            else f"every service within {LIMIT_PCT:g} %"
        ),
        f"leak check, episodes {k_mid} -> {len(after)} (after the warm-up): "
        + (
            f"still growing by more than {STILL_GROWING_PCT:g} %: "
            + ", ".join(f"{n} ({growth(middle, n):+.1f} %)" for n in growing)
            if growing
            else f"no service grew by more than {STILL_GROWING_PCT:g} %"
            + (f" (most: {top} {growth(middle, top):+.1f} %)" if top else "")
        ),
    ]
    return lines


def main() -> None:
    sigterm_exits()  # a SIGTERM still stops the services this script starts
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="episodes, seeds 0..N-1")
    parser.add_argument("--scene", default="demo", help="scene name (default demo)")
    parser.add_argument("--policy", default="random", help="selection policy")
    parser.add_argument("--max-picks", type=int, default=10, help="pick budget")
    parser.add_argument(
        "--memory-every", type=int, default=10, help="print memory every N episodes (10)"
    )
    parser.add_argument(
        "--grasp-processes", type=int, default=1, help="the grasp service's --processes (1)"
    )
    args = parser.parse_args()
    manifest = DEFAULT_MANIFEST
    if args.grasp_processes > 1:
        manifest = manifest.with_args(K.GRASP, ("--processes", str(args.grasp_processes)))
    os.environ.setdefault("MUJOCO_GL", "egl")
    ns = "bench"
    keys = K.Keys(ns)
    results: list[m.EpisodeResult] = []
    logs = Path(tempfile.mkdtemp(prefix="torc-bench-"))
    with (
        Router(free_port()) as router,
        Supervisor(manifest, router.endpoint, ns, log_dir=logs) as sup,
    ):
        sup.wait_ready(120.0)
        after: list[dict[str, float]] = []  # each episode's memory per service [MB]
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
                memory = resident_mb(sup.pids())
                after.append(memory)
                print(
                    f"seed {seed}: {'success' if r.success else 'failure'} ({r.reason}), "
                    f"picks {r.picks}, drops {r.drops}, {r.total_s:.1f} s"
                    + ("" if r.success else f" - {r.detail}"),
                    flush=True,
                )
                if args.memory_every > 0 and (seed + 1) % args.memory_every == 0:
                    print(f"  memory after episode {seed + 1} [MB]: "
                          + ", ".join(f"{k} {v:.0f}" for k, v in sorted(memory.items())),
                          flush=True)  # fmt: skip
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
    if after:
        print_memory(after[0], after[-1], len(results))
    for line in leak_check(after):
        print(line)


if __name__ == "__main__":
    main()
