"""Resident memory of one service over many rounds of recorded requests: leak or warm-up.

Reads the `.req` / `.rep` pairs written by ``benchmarks.profile_episode --record DIR`` (one
or more directories, e.g. two seeds' episodes) and sends every request whose key names
`--service` to one instance of that service, as the bus would (decode the bytes, call on
one worker thread, encode the reply), `--rounds` times over. Each round is one more episode
for perception: its `episode_id` gets a round suffix, so the service starts a fresh volume
as it does for every new episode. RSS (VmRSS) is printed after round 1 and every `--every`
rounds, split as /proc reports it: anon (the heap, where a leak grows), file (library
pages, touched as code paths first run) and shmem (shared memory, e.g. Zenoh's pools).
Growth that keeps going is a leak; growth that stops after a few rounds is warm-up. The
last round's replies are compared with the recorded ones (timing fields ignored).

In this process (default) it also counts live Python objects, and with `--tracemalloc` it
prints Python's traced heap and the allocation sites that round 1 kept (warm-up) and that
grew from round 1 to the last. `--bus` instead runs the service in its own process
(``python -m services.<name>``) behind an in-process router and measures that process, so
the transport's memory (Zenoh buffers and shared-memory pools) is counted as in a cell.

Run: ``.venv/bin/python -m benchmarks.service_memory out/requests/clutter_0000 --service grasp
--rounds 30`` (add ``--bus`` for the service in its own process).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import subprocess
import sys
import tracemalloc
import typing
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import msgpack

from benchmarks.replay_requests import _differences, _service, _strip
from protocol import codec
from protocol import keys as K
from protocol.bus import Bus
from protocol.router import Router
from services.common.service import Service
from services.launch.demo import free_port

BUS_NS = "memory"
CALL_TIMEOUT_S = 300.0  # one request [s]; grasp plans take seconds on a loaded machine


def resident_mb(pid: int | str = "self") -> dict[str, float]:
    """Resident set size [MB] of process `pid` and its parts, from /proc/PID/status.

    Keys: "rss" (VmRSS) = "anon" (the heap: what a leak grows) + "file" (mapped library
    pages, touched as code paths first run) + "shmem" (shared memory, e.g. Zenoh's pool).
    """
    fields = {"VmRSS:": "rss", "RssAnon:": "anon", "RssFile:": "file", "RssShmem:": "shmem"}
    out = dict.fromkeys(fields.values(), 0.0)
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        name = line.split(maxsplit=1)[0] if line else ""
        if name in fields:
            out[fields[name]] = int(line.split()[1]) / 1024
    return out


def _round_request(request: Any, episode: str) -> Any:
    """The request as the service would see it in `episode` (a new episode id per round and
    directory: recordings all use the same id)."""
    episode_id = getattr(request, "episode_id", "")
    if episode_id:
        return dataclasses.replace(request, episode_id=f"{episode_id}-{episode}")
    return request


Send = Callable[[str, Any], bytes]  # endpoint, request -> encoded reply
Recorded = tuple[Path, bytes, bytes]  # the request's path, its bytes, the recorded reply's


def _in_process(service: Service) -> Send:
    """Call `service`'s handler as the bus's worker does, and encode the reply."""
    handlers = {ep.name: ep.handler for ep in service.endpoints()}
    return lambda endpoint, request: codec.encode(handlers[endpoint](request))


def _over_bus(bus: Bus, ns: str, service: Service) -> Send:
    """Call the service process on the bus; the reply re-encoded for the comparison."""
    keys = K.Keys(ns)
    replies = {ep.name: typing.get_type_hints(ep.handler)["return"] for ep in service.endpoints()}

    def send(endpoint: str, request: Any) -> bytes:
        key = keys.endpoint(service.name, endpoint)
        return codec.encode(bus.call(key, request, replies[endpoint], CALL_TIMEOUT_S))

    return send


def _round(recorded: list[Recorded], types: dict, send: Send, r: int) -> int:
    """Send every recorded request once (round `r`); the number answered as recorded."""
    same = 0
    for path, request_bytes, reply_bytes in recorded:
        endpoint = path.stem.rsplit("-", 1)[-1]
        episode = f"{path.parent.as_posix()}-r{r}"
        request = _round_request(codec.decode(request_bytes, types[endpoint]), episode)
        reply = send(endpoint, request)
        old = _strip(codec.plain_arrays(msgpack.unpackb(reply_bytes, strict_map_key=False)))
        same += not _differences(old, _strip(msgpack.unpackb(reply, strict_map_key=False)))
    return same


def _frames(traceback: tracemalloc.Traceback) -> list[tracemalloc.Frame]:
    """The allocating frame and the innermost frame of torc's own code above it."""
    inner = traceback[-1]  # most recent last (tracemalloc's order)
    ours = next((f for f in reversed(traceback) if "site-packages" not in f.filename), inner)
    return [inner] if ours == inner else [inner, ours]


def _print_growth(
    now: tracemalloc.Snapshot, before: tracemalloc.Snapshot, what: str, top: int
) -> None:
    """The `top` allocation sites that grew most from `before` to `now`."""
    print(f"top {top} growing allocation sites, {what}:")
    for stat in now.compare_to(before, "traceback")[:top]:
        print(f"  {stat.size_diff / 1024:+9.1f} KiB {stat.count_diff:+7d} blocks "
              f"(now {stat.size / 1024:.1f} KiB)")  # fmt: skip
        for frame in _frames(stat.traceback):
            print(f"      {frame.filename}:{frame.lineno}")


def _line(round_index: int, traced: bool, pid: int | None) -> str:
    mb = resident_mb("self" if pid is None else pid)
    text = (
        f"round {round_index:4d}: RSS {mb['rss']:6.1f} MB (anon {mb['anon']:6.1f}, "
        f"file {mb['file']:5.1f}, shmem {mb['shmem']:5.1f})"
    )
    if pid is not None:
        return text
    gc.collect()
    text += f", {len(gc.get_objects()):7d} objects"
    if traced:
        current, peak = tracemalloc.get_traced_memory()
        text += f", traced {current / 2**20:6.1f} MB (peak {peak / 2**20:.1f} MB)"
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", type=Path, nargs="+", help="profile_episode --record dirs")
    parser.add_argument("--service", default=K.GRASP, help="grasp, motion or perception")
    parser.add_argument("--rounds", type=int, default=30, help="passes over the requests")
    parser.add_argument("--every", type=int, default=5, help="print every N rounds")
    parser.add_argument("--tracemalloc", action="store_true", help="also trace Python's heap")
    parser.add_argument("--top", type=int, default=15, help="growing sites listed")
    parser.add_argument(
        "--main-thread",
        action="store_true",
        help="call the handlers on the main thread (default: one worker thread, as the bus)",
    )
    parser.add_argument(
        "--bus",
        action="store_true",
        help="run the service in its own process behind a router; measure that process",
    )
    args = parser.parse_args()
    paths = [p for d in args.dirs for p in sorted(d.glob(f"*-{args.service}-*.req"))]
    if not paths:
        raise SystemExit(f"no recorded {args.service} requests in {args.dirs}")
    if args.bus and args.tracemalloc:
        raise SystemExit("--tracemalloc traces this process: use it without --bus")
    recorded = [(p, p.read_bytes(), p.with_suffix(".rep").read_bytes()) for p in paths]
    service = _service(args.service)
    where = "over the bus, the service in its own process" if args.bus else "in this process"
    print(f"{args.service}: {len(recorded)} requests a round, {args.rounds} rounds, {where}")
    with contextlib.ExitStack() as stack:
        pid: int | None = None
        if args.bus:
            router = stack.enter_context(Router(free_port()))
            process = stack.enter_context(subprocess.Popen(
                [sys.executable, "-m", f"services.{args.service}", "--connect",
                 router.endpoint, "--ns", BUS_NS, "--instance", "0"],
                stdout=subprocess.DEVNULL,
            ))  # fmt: skip
            stack.callback(process.terminate)
            bus = stack.enter_context(Bus.connect(router.endpoint, "service_memory"))
            bus.wait_alive(K.Keys(BUS_NS).alive(args.service, "0"), 120.0)
            send, pid = _over_bus(bus, BUS_NS, service), process.pid
        else:
            send = _in_process(service)
        same = _rounds(args, recorded, service, send, pid)
    sys.exit(0 if same == len(recorded) else 1)


def _rounds(
    args: argparse.Namespace,
    recorded: list[Recorded],
    service: Service,
    send: Send,
    pid: int | None,
) -> int:
    """Run the rounds, printing memory as they go; the last round's same answers."""
    types = {ep.name: ep.request for ep in service.endpoints()}
    if args.tracemalloc:
        tracemalloc.start(10)
    print(_line(0, args.tracemalloc, pid))
    start = tracemalloc.take_snapshot() if args.tracemalloc else None
    first: tracemalloc.Snapshot | None = None
    worker = None if args.main_thread else ThreadPoolExecutor(1, thread_name_prefix="handler")
    same = 0
    for r in range(1, args.rounds + 1):
        if worker is None:
            same = _round(recorded, types, send, r)
        else:
            same = worker.submit(_round, recorded, types, send, r).result()
        if r == 1 or r % args.every == 0 or r == args.rounds:
            print(_line(r, args.tracemalloc, pid), flush=True)
        if r == 1 and args.tracemalloc:
            first = tracemalloc.take_snapshot()
    if worker is not None:
        worker.shutdown()
    print(f"same answers in round {args.rounds}: {same}/{len(recorded)}")
    if start is not None and first is not None:
        _print_growth(first, start, "kept by round 1 (warm-up)", args.top)
        _print_growth(tracemalloc.take_snapshot(), first, f"round 1 -> {args.rounds}", args.top)
    return same


if __name__ == "__main__":
    main()
