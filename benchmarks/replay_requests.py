"""Replay recorded requests to one service in this process: its time and whether it answers
the same.

Reads the `.req` / `.rep` pairs written by ``benchmarks.profile_episode --record DIR``,
sends every request whose key names `--service` (e.g. `grasp`, `motion`) to a fresh
instance of that service's handler, times each call and compares the new reply with the
recorded one field by field, ignoring the timing fields (`elapsed_s`, `planning_s`).
A change that should not alter behaviour must print `same answers: N/N`. Requests run in
recorded order, so what a service remembers across requests (the grasp planner's memo of
unmoved objects) is used as in an episode; with `--repeats` above 1 the later runs of a
request also find that request's own work remembered, so time with the default 1.
The simulator (`--service sim`) replays from the episode's recorded reset, in order; its
physics is deterministic, so `--exact` compares arrays bit for bit (default: to 1e-9).

Run: ``.venv/bin/python -m benchmarks.replay_requests out/requests/clutter_0000 --service grasp``.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from protocol import codec
from protocol import keys as K
from services.common.service import Service

TIMING_FIELDS = frozenset({"elapsed_s", "planning_s"})


def _service(name: str, processes: int) -> Service:
    if name == K.GRASP:
        from services.grasp.service import GraspService

        return GraspService(processes=processes)
    if name == K.MOTION:
        from services.motion.service import MotionService

        return MotionService()
    if name == K.PERCEPTION:
        from services.perception.service import PerceptionService

        return PerceptionService()
    if name == K.SIM:
        from services.sim.service import SimConfig, SimService

        return SimService(SimConfig())
    raise SystemExit(f"replay supports grasp, motion, perception and sim, not {name!r}")


def _strip(value: Any, ignored: frozenset[str] = TIMING_FIELDS) -> Any:
    """The decoded wire value with the `ignored` fields removed (maps walked recursively)."""
    if isinstance(value, dict):
        return {k: _strip(v, ignored) for k, v in value.items() if k not in ignored}
    if isinstance(value, list):
        return [_strip(v, ignored) for v in value]
    return value


def _differences(old: Any, new: Any, path: str = "", atol: float = 1e-9) -> list[str]:
    """Paths where two decoded wire values differ (arrays compared to `atol`; 0: bit for
    bit)."""
    if isinstance(old, dict) and isinstance(new, dict):
        if set(old) != set(new):
            return [f"{path}: keys {sorted(set(old) ^ set(new))}"]
        out: list[str] = []
        if {"dtype", "shape", "data"} <= set(old):
            a = np.frombuffer(old["data"], old["dtype"]) if old["data"] else np.zeros(0)
            b = np.frombuffer(new["data"], new["dtype"]) if new["data"] else np.zeros(0)
            if atol == 0.0:
                same = old["shape"] == new["shape"] and old["data"] == new["data"]
            else:
                same = old["shape"] == new["shape"] and np.allclose(a, b, rtol=0, atol=atol)
            return [] if same else [f"{path}: array differs"]
        for k in old:
            out += _differences(old[k], new[k], f"{path}.{k}", atol)
        return out
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return [f"{path}: {len(old)} vs {len(new)} items"]
        pairs = enumerate(zip(old, new, strict=True))
        return [d for i, (a, b) in pairs for d in _differences(a, b, f"{path}[{i}]", atol)]
    return [] if old == new else [f"{path}: {old!r} -> {new!r}"[:200]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="directory written by profile_episode --record")
    parser.add_argument("--service", default=K.GRASP, help="grasp, motion, perception or sim")
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="timed runs per request (default 1; see the docstring)",
    )
    parser.add_argument(
        "--ignore",
        action="append",
        default=[],
        metavar="FIELD",
        help="also leave this field out of the comparison (repeatable), e.g. rejected: "
        "the grasp planner's diagnostic counts",
    )
    parser.add_argument(
        "--processes", type=int, default=1, help="grasp: planning worker processes (default 1)"
    )
    parser.add_argument("--profile", type=int, metavar="N", help="cProfile the calls, print top N")
    parser.add_argument(
        "--exact",
        action="store_true",
        help="compare arrays bit for bit instead of to 1e-9 (the simulator's physics is "
        "deterministic: a change meant to keep it must give the same bytes)",
    )
    args = parser.parse_args()
    if args.service == K.SIM and args.repeats != 1:
        parser.error(
            "--service sim replays the episode's physics once, in order: a repeat would "
            "execute each trajectory again from where the last one ended"
        )
    os.environ.setdefault("MUJOCO_GL", "egl")  # the simulator's observations render
    ignored = TIMING_FIELDS | frozenset(args.ignore)
    profiler = cProfile.Profile() if args.profile else None
    requests = sorted(args.dir.glob(f"*-{args.service}-*.req"))
    if not requests:
        raise SystemExit(f"no recorded {args.service} requests in {args.dir}")
    service = _service(args.service, args.processes)
    routes = {ep.name: (ep.request, ep.handler) for ep in service.endpoints()}
    times: dict[str, list[float]] = {}
    same = 0
    for path in requests:
        endpoint = path.stem.rsplit("-", 1)[-1]
        request_type, handler = routes[endpoint]
        request = codec.decode(path.read_bytes(), request_type)
        best = float("inf")
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            if profiler is not None:
                profiler.enable()
            reply = handler(request)
            if profiler is not None:
                profiler.disable()
            best = min(best, time.perf_counter() - t0)
        times.setdefault(endpoint, []).append(best)
        old_wire = codec.plain_arrays(
            msgpack.unpackb(path.with_suffix(".rep").read_bytes(), strict_map_key=False)
        )
        old = _strip(old_wire, ignored)
        new = _strip(msgpack.unpackb(codec.encode(reply), strict_map_key=False), ignored)
        diffs = _differences(old, new, atol=0.0 if args.exact else 1e-9)
        same += not diffs
        if diffs:
            print(f"{path.stem}: {len(diffs)} differences, first: {diffs[0]}")
    for endpoint, ts in times.items():
        print(f"{args.service}/{endpoint}: {len(ts)} calls, mean {statistics.mean(ts):.3f} s, "
              f"median {statistics.median(ts):.3f} s, total {sum(ts):.2f} s")  # fmt: skip
    if profiler is not None:
        pstats.Stats(profiler).sort_stats("tottime").print_stats(args.profile)
    print(f"same answers: {same}/{len(requests)}")
    service.close()
    sys.exit(0 if same == len(requests) else 1)


if __name__ == "__main__":
    main()
