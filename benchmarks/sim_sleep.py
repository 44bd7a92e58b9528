"""The simulator with and without sleeping bodies on recorded episodes: time and outcomes.

Replays the simulator's requests recorded by ``benchmarks.profile_episode --record DIR``
(reset, observe, execute, in order) to a fresh simulator service, once with MuJoCo's
sleeping on (torc's default) and once with it off, and prints for every execution the
wall time of both and the held, binned and dropped objects of both next to the recorded
ones. Then the total execution time of both and the ratio.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.sim_sleep out/requests/clutter_0000-dg``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from services.sim.service import SimConfig, SimService


def _outcome(result: m.ExecutionResult) -> str:
    return f"held {result.held_object_id} bin {result.in_bin_ids} dropped {result.dropped_ids}"


def replay(requests: list[Path], sleep: bool) -> list[tuple[float, m.ExecutionResult]]:
    """(wall time [s], result) of each recorded execute request, replayed in order."""
    service = SimService(SimConfig(sleep=sleep))
    routes = {ep.name: (ep.request, ep.handler) for ep in service.endpoints()}
    out = []
    for path in requests:
        request_type, handler = routes[path.stem.rsplit("-", 1)[-1]]
        request = codec.decode(path.read_bytes(), request_type)
        t0 = time.perf_counter()
        reply = handler(request)
        if isinstance(reply, m.ExecutionResult):
            out.append((time.perf_counter() - t0, reply))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="directory written by profile_episode --record")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    requests = sorted(args.dir.glob(f"*-{K.SIM}-*.req"))
    executes = [p for p in requests if p.stem.endswith(K.SIM_EXECUTE)]
    if not executes:
        raise SystemExit(f"no recorded sim requests in {args.dir}")
    load = os.getloadavg()[0]
    awake = replay(requests, sleep=False)
    asleep = replay(requests, sleep=True)
    same = 0
    for path, (t_off, off), (t_on, on) in zip(executes, awake, asleep, strict=True):
        recorded = codec.decode(path.with_suffix(".rep").read_bytes(), m.ExecutionResult)
        agree = _outcome(on) == _outcome(off) == _outcome(recorded)
        same += agree
        line = f"{path.stem}: {t_off:6.2f} s -> {t_on:6.2f} s  sleep: {_outcome(on)}"
        if not agree:
            line += f"  | no sleep: {_outcome(off)} | recorded: {_outcome(recorded)}"
        print(line)
    total_off, total_on = sum(t for t, _ in awake), sum(t for t, _ in asleep)
    print(f"execution total: {total_off:.1f} s without sleeping, {total_on:.1f} s with "
          f"({total_off / total_on:.1f}x); same outcome at {same}/{len(executes)} executions; "
          f"load {load:.1f} at start")  # fmt: skip


if __name__ == "__main__":
    main()
