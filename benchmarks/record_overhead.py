"""What recording costs an episode: the same episode with and without `--record`, alternating.

Starts one cell (router, sim, perception, grasp, motion, RANDOM, planner with step
snapshots, each its own process, as `torc up` runs them), then runs the same episode
(scene, seed, policy) `--rounds` times with recording and `--rounds` times without, in
alternating order (off-on, on-off, ...) so that drifting machine load hits both alike.
Each episode goes through the same client code as `torc episode` (`follow_episode`, and
a `RecordTopic` writing the MCAP file in this process).

Prints, per mode, the median wall time as the client sees it (request sent to file
closed), the planner's own episode time, and their ratios recorded / not recorded (also
the median of the per-round ratios). Wall times on a loaded machine vary far more than 5%,
so it also prints the CPU time each episode cost (every service process, plus this
process: the router and the recording client): on a machine whose cores are all busy an
episode slows by about the extra CPU time over the CPU time of the whole episode.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.record_overhead --rounds 5``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path

from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.launch.demo import free_port
from services.launch.episode import follow_episode
from services.launch.manifest import lean_cell
from services.launch.supervisor import Supervisor, sigterm_exits
from services.record.sink import RecordTopic, info_of

NS = "overhead"
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")
MANIFEST = lean_cell("record_overhead", planner_args=("--policy", "random"))


def cpu_s(pids: dict[str, int]) -> dict[str, float]:
    """CPU time (user + system) so far of each service process and of this one [s]."""
    out = {"client+router": time.process_time()}
    for name, pid in pids.items():
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        out[name] = (int(fields[11]) + int(fields[12])) * TICK_S  # utime, stime
    return out


def episode(bus: Bus, topic: RecordTopic, args: argparse.Namespace, k: int, record: Path | None):
    """(client wall time [s], the planner's result, recorded file size [bytes]) of one run."""
    request = m.EpisodeRequest(
        scene=args.scene, policy=args.policy, seed=args.seed, max_picks=args.max_picks,
        episode_id=f"overhead-{k}-{'on' if record else 'off'}", record=record is not None,
    )  # fmt: skip
    t0 = time.perf_counter()
    if record is None:
        result, size = follow_episode(bus, NS, request, lambda e: None, threading.Event()), 0
    else:
        with topic.recording(request.episode_id, record, info_of(request, NS)) as file:
            result = follow_episode(bus, NS, request, lambda e: None, threading.Event())
            file.wait_last()
        size = file.close().size_bytes
    if result is None:
        raise SystemExit("the episode was interrupted")
    return time.perf_counter() - t0, result, size


def _report(wall, planner, cpu, sizes, picks) -> None:
    for name, times in (("client wall", wall), ("planner episode", planner)):
        t_off, t_on = statistics.median(times[False]), statistics.median(times[True])
        paired = statistics.median(b / a for a, b in zip(times[False], times[True], strict=True))
        print(f"median {name} time: off {t_off:.2f} s, on {t_on:.2f} s, ratio on/off "
              f"{t_on / t_off:.3f} (median of the {len(times[True])} per-round ratios "
              f"{paired:.3f})")  # fmt: skip
    names = sorted(cpu[False][0])
    med = {on: {n: statistics.median(c[n] for c in cpu[on]) for n in names} for on in cpu}
    total = {on: sum(med[on].values()) for on in med}
    extra = {n: med[True][n] - med[False][n] for n in names}
    print("median CPU time per episode [s], off -> on: " + ", ".join(
        f"{n} {med[False][n]:.2f} -> {med[True][n]:.2f}" for n in names
    ))  # fmt: skip
    own = extra.get("planner", 0.0) + extra["client+router"]
    more = total[True] - total[False]
    print(f"CPU time per episode, all processes: off {total[False]:.2f} s, on {total[True]:.2f} s "
          f"({more:+.2f} s, {more / total[False]:+.1%}); the processes that record (planner, "
          f"client+router): {own:+.2f} s ({own / total[False]:+.1%} of an episode's CPU time); "
          f"the other services do the same work in both modes: their {more - own:+.2f} s is "
          "noise")  # fmt: skip
    print(f"recording size: median {statistics.median(sizes) / 1e6:.1f} MB per episode; "
          f"outcomes (picks, reason) seen: {sorted(picks)}")  # fmt: skip


def main() -> None:
    sigterm_exits()  # a SIGTERM still stops the services this script starts
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="episodes per mode (default 5)")
    parser.add_argument("--scene", default="demo", help="scene (default demo)")
    parser.add_argument("--policy", default="random", help="policy (default random)")
    parser.add_argument("--seed", type=int, default=1, help="episode seed (default 1)")
    parser.add_argument("--max-picks", type=int, default=3, help="pick budget (default 3)")
    args = parser.parse_args()
    wall: dict[bool, list[float]] = {False: [], True: []}
    planner: dict[bool, list[float]] = {False: [], True: []}
    cpu: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    sizes, picks = [], set()
    with tempfile.TemporaryDirectory(prefix="record-overhead-") as tmp:
        router = Router(free_port())
        sup = Supervisor(MANIFEST, router.endpoint, NS, Path(tmp) / "logs")
        sup.start()
        try:
            sup.wait_ready(240.0)
            pids = {i.rsplit("-", 1)[0]: pid for i, pid in sup.pids().items()}
            with Bus.connect(router.endpoint, "record-overhead") as bus:
                topic = RecordTopic(bus, [NS])  # what `torc episode --record` subscribes to
                episode(bus, topic, args, -1, None)  # warm-up: first reset, caches, imports
                for k in range(args.rounds):
                    for on in (k % 2 == 1, k % 2 == 0):
                        path = Path(tmp) / f"ep{k}.mcap" if on else None
                        before = cpu_s(pids)
                        t, result, size = episode(bus, topic, args, k, path)
                        after = cpu_s(pids)
                        cpu[on].append({n: after[n] - before[n] for n in after})
                        wall[on].append(t)
                        planner[on].append(result.total_s)
                        picks.add((result.picks, result.reason))
                        if path is not None:
                            sizes.append(size)
                            os.remove(path)
                        print(f"round {k} record={'on ' if on else 'off'}: {t:6.2f} s client, "
                              f"{result.total_s:6.2f} s planner, "
                              f"{sum(cpu[on][-1].values()):6.2f} s CPU, {result.picks} picks "
                              f"{result.reason}" + (f", {size / 1e6:.1f} MB" if on else ""),
                              flush=True)  # fmt: skip
        finally:
            sup.stop()
            router.close()
    _report(wall, planner, cpu, sizes, picks)


if __name__ == "__main__":
    main()
