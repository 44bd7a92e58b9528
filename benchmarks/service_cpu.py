"""CPU time per demo step of each service process, and of its busiest threads.

Runs one warm-up episode and then `--seeds` demo episodes in one cell of the default
manifest (each service its own process, as in `torc demo`), and prints, per service, the
CPU time (user + system, from /proc, the processes it started included) that the measured
episodes took, per step, with its three busiest threads. CPU time, unlike wall time, shows
work that runs beside the episode's critical path: threads that spin while they wait
(OpenBLAS's workers did, 0.2 s per step in the grasp service), or work after a reply.
Compare two settings in one run with `--env`: each value runs in its own cell, in turn,
`--rounds` times.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.service_cpu --env OPENBLAS_NUM_THREADS=2
--env OPENBLAS_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from benchmarks.demo_episodes import _children_by_parent, _descendants
from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.launch.demo import free_port
from services.launch.manifest import DEFAULT_MANIFEST
from services.launch.supervisor import Supervisor, sigterm_exits

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")
_SHOWN = ("sim", "perception", "grasp", "motion", "planner")


def _stat_fields(path: Path) -> list[str]:
    """The fields of a /proc `stat` file after the command name (field 3 on)."""
    return path.read_text().rsplit(")", 1)[1].split()


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) of each live thread of `pid`, keyed by thread id."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):  # the thread ended
            fields = _stat_fields(task / "stat")
            out[task.name] = (int(fields[11]) + int(fields[12])) * _TICK_S
    return out


def process_cpu_s(pid: int) -> float:
    """CPU seconds of process `pid`: all its threads, ended ones included, and its
    children that ended and were waited for."""
    fields = _stat_fields(Path(f"/proc/{pid}/stat"))
    return sum(int(f) for f in fields[11:15]) * _TICK_S  # utime, stime, cutime, cstime


def _snapshot(sup: Supervisor) -> dict[str, tuple[float, dict[str, float]]]:
    """Per service instance: (CPU seconds of it and of the processes it started, CPU
    seconds per live thread of them keyed ``"<pid>:<tid>"``)."""
    children = _children_by_parent()
    out: dict[str, tuple[float, dict[str, float]]] = {}
    for name, pid in sup.pids().items():
        total, threads = 0.0, {}
        for p in _descendants(pid, children):
            with contextlib.suppress(OSError):  # the process ended
                total += process_cpu_s(p)
                threads.update({f"{p}:{k}": v for k, v in thread_cpu_s(p).items()})
        out[name] = (total, threads)
    return out


def _measure(env: dict[str, str], args: argparse.Namespace) -> tuple[int, float, dict]:
    """(steps, wall [s], per service: (CPU [s], top three threads' CPU [s])) of one cell."""
    ns, keys = "cpu", K.Keys("cpu")
    with (
        tempfile.TemporaryDirectory(prefix="torc-cpu-") as logs,
        Router(free_port()) as router,
        Supervisor(DEFAULT_MANIFEST, router.endpoint, ns, log_dir=Path(logs), env=env) as sup,
        Bus.connect(router.endpoint, "bench") as bus,
    ):
        sup.wait_ready(120.0)

        def episode(seed: int, eid: str) -> m.EpisodeResult:
            request = m.EpisodeRequest(
                scene=args.scene, policy=args.policy, seed=seed, max_picks=10, episode_id=eid
            )
            return bus.call(
                keys.endpoint(K.PLANNER, K.PLANNER_RUN), request, m.EpisodeResult, 1800.0
            )

        episode(1000, "warm-up")  # first renders, imports and caches
        pids, before, t0, steps = sup.pids(), _snapshot(sup), time.perf_counter(), 0
        for seed in range(args.seeds):
            steps += len(episode(seed, f"e{seed}").steps)
        wall, after = time.perf_counter() - t0, _snapshot(sup)
        restarted = sorted(n for n, pid in pids.items() if sup.pids().get(n) != pid)
    if steps == 0:
        raise SystemExit("the measured episodes took no step: nothing to divide by")
    if restarted:
        raise SystemExit(f"services restarted during the measurement: {restarted}")
    per_service = {}
    for name, (total, threads) in after.items():
        old_total, old_threads = before.get(name, (0.0, {}))
        used = [v - old_threads.get(k, 0.0) for k, v in threads.items()]
        per_service[name] = (total - old_total, sorted(used, reverse=True)[:3])
    return steps, wall, per_service


def _settings(texts: list[str]) -> list[dict[str, str]]:
    """The `--env` values as environments; `[{}]` (the defaults) when none is given."""
    settings = []
    for text in texts or [""]:
        pairs = [kv for kv in text.split(",") if kv]
        if any("=" not in kv or kv.startswith("=") for kv in pairs):
            raise SystemExit(f"--env takes KEY=VALUE[,KEY=VALUE], got {text!r}")
        settings.append(dict(kv.split("=", 1) for kv in pairs))
    return settings


def main() -> None:
    sigterm_exits()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="measured episodes per cell (3)")
    parser.add_argument("--rounds", type=int, default=1, help="cells per --env setting (1)")
    parser.add_argument("--scene", default="demo", help="scene name (default demo)")
    parser.add_argument("--policy", default="random", help="selection policy (random)")
    parser.add_argument(
        "--env", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
        help="environment of the services for one setting; repeat to compare settings "
        "(default: one setting, the launcher's defaults)",
    )  # fmt: skip
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    settings = _settings(args.env)
    results: dict[int, list[tuple[int, float, dict]]] = defaultdict(list)
    for r in range(args.rounds):
        for i, env in enumerate(settings):
            steps, wall, services = _measure(env, args)
            results[i].append((steps, wall, services))
            cpu = sum(c for c, _ in services.values())
            print(
                f"round {r + 1} {env or 'defaults'}: {steps} steps, {wall / steps:.2f} s wall "
                f"and {cpu / steps:.2f} s CPU per step",
                flush=True,
            )
    for i, env in enumerate(settings):
        runs = results[i]
        steps = sum(s for s, _, _ in runs)
        print(f"\n{env or 'defaults'}: {steps} steps over {len(runs)} cell(s); per step:")
        print(f"  wall {sum(w for _, w, _ in runs) / steps:.3f} s (medians of rounds "
              f"{statistics.median(w / s for s, w, _ in runs):.3f} s)")  # fmt: skip
        cpu_total = 0.0
        for name in sorted(runs[0][2]):
            if name.split("-")[0] not in _SHOWN:
                continue
            cpu = sum(r[2][name][0] for r in runs if name in r[2]) / steps
            top = runs[-1][2][name][1]
            cpu_total += cpu
            threads = ", ".join(f"{t / runs[-1][0]:.3f}" for t in top)
            print(f"  {name:14s} CPU {cpu:.3f} s   busiest threads (last round) {threads} s")
        others = sum(c for r in runs for n, (c, _) in r[2].items() if n.split("-")[0] not in _SHOWN)
        print(f"  other services CPU {others / steps:.3f} s; all services "
              f"{cpu_total + others / steps:.3f} s")  # fmt: skip


if __name__ == "__main__":
    main()
