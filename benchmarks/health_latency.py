"""Health latency of the sim while it idles and while it executes a long trajectory.

Issue 10's goal: "health answers within 100 ms while the sim executes" (health runs on a
control-plane worker of its own, `protocol.bus`). Starts a router and the sim service alone,
in its own process as `torc up` starts it, and times `--n` health calls (`--gap-s` apart)
with the sim idle, then `--n` health calls made while a sim/execute runs: a trajectory that
holds the arm where it is for `--hold-s` simulated seconds (default 120, the longest request
the sim accepts; it runs faster than real time, a 10 s hold takes well under 1 s of wall
time), sent again until `--n` health calls have started and ended within executions.
Prints median / p90 / max latency [ms] of both, each execution's wall time (the sim's own
and the caller's) and the load average at start and end. Exit code 1 when a health call
failed or the p90 while executing is over 100 ms.

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.health_latency [--n 50] [--hold-s 120]

Figures depend on the machine's load: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import TorcError
from protocol.router import Router
from services.launch.manifest import DEFAULT_MANIFEST, Manifest
from services.launch.supervisor import Supervisor, sigterm_exits
from services.robot.trajectory import MAX_REQUEST_S, MAX_SEGMENT_S

NS = "healthlat"
KEYS = K.Keys(NS)
CELL = Manifest(name="health_latency", services=(DEFAULT_MANIFEST.spec(K.SIM),))
GOAL_MS = 100.0  # issue 10: health answers within 100 ms while the sim executes
HEALTH_TIMEOUT_S = 5.0  # a health call slower than this counts as failed [s]
EXECUTE_TIMEOUT_S = 300.0  # the caller's deadline of one hold [s]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Executions:
    """The holds sent while health is timed.

    Attributes:
        spans: (sent, replied) `time.perf_counter()` of each finished execution.
        results: their results, with the caller's round trip [s].
        running_since: when the execution in flight was sent; None when none is.
        errors: what failed executions raised.
    """

    spans: list[tuple[float, float]] = field(default_factory=list)
    results: list[tuple[m.ExecutionResult, float]] = field(default_factory=list)
    running_since: float | None = None
    errors: list[str] = field(default_factory=list)


def hold(q_rad: np.ndarray, hold_s: float) -> m.ExecuteRequest:
    """Hold the arm at `q_rad` for `hold_s` simulated seconds, gripper untouched, in as few
    segments as the sim's limit per segment allows."""
    pieces = int(np.ceil(hold_s / MAX_SEGMENT_S))
    segment = m.TrajectorySegment(
        name="move", times_s=np.array([0.0, hold_s / pieces]), q_rad=np.vstack([q_rad, q_rad]),
        gripper_after="none", planning_s=0.0,
    )  # fmt: skip
    return m.ExecuteRequest(segments=[segment] * pieces, expected_object_id=0)


def health_ms(bus: Bus) -> float | None:
    """One health call's latency [ms]; None when it failed."""
    t0 = time.perf_counter()
    try:
        bus.call(KEYS.endpoint(K.SIM, K.HEALTH), m.HealthRequest(), m.HealthReply, HEALTH_TIMEOUT_S)
    except TorcError:
        return None
    return (time.perf_counter() - t0) * 1e3


def idle(bus: Bus, n: int, gap_s: float) -> list[float | None]:
    """`n` health latencies [ms] with nothing else asked of the sim."""
    out = []
    for _ in range(n):
        out.append(health_ms(bus))
        time.sleep(gap_s)
    return out


def executing(
    bus: Bus, n: int, gap_s: float, hold_s: float, q_rad: np.ndarray
) -> tuple[list[float | None], Executions]:
    """`n` health latencies [ms] of calls that started and ended within an execution."""
    runs = Executions()
    done = threading.Event()
    lock = threading.Lock()

    def execute_loop() -> None:
        q = q_rad
        while not done.is_set():
            with lock:
                runs.running_since = sent = time.perf_counter()
            try:
                result = bus.call(
                    KEYS.endpoint(K.SIM, K.SIM_EXECUTE), hold(q, hold_s), m.ExecutionResult,
                    EXECUTE_TIMEOUT_S,
                )  # fmt: skip
            except TorcError as exc:
                runs.errors.append(str(exc))
                done.set()
                break
            finally:
                replied = time.perf_counter()
                with lock:
                    runs.running_since = None
            runs.spans.append((sent, replied))
            runs.results.append((result, replied - sent))
            q = result.final_q_rad

    worker = threading.Thread(target=execute_loop, name="execute", daemon=True)
    worker.start()
    out: list[float | None] = []
    while len(out) < n and not done.is_set():
        with lock:
            since = runs.running_since
        started = time.perf_counter()
        latency = health_ms(bus)
        with lock:
            still = runs.running_since == since
        if since is not None and still and started > since + 0.05:  # the sim got the hold
            out.append(latency)
        time.sleep(gap_s)
    done.set()
    worker.join()
    return out, runs


def stats(latencies: list[float | None]) -> str:
    """median / p90 / max [ms] of the calls that answered, and how many failed."""
    ok = np.array([x for x in latencies if x is not None])
    failed = len(latencies) - len(ok)
    if not len(ok):
        return f"no health reply in {len(latencies)} calls"
    return (
        f"median {np.median(ok):6.1f} ms, p90 {np.percentile(ok, 90):6.1f} ms, "
        f"max {ok.max():6.1f} ms over {len(ok)} calls"
        + (f"; {failed} FAILED (no reply within {HEALTH_TIMEOUT_S:g} s)" if failed else "")
    )


def main(argv: list[str] | None = None) -> int:
    sigterm_exits()  # a SIGTERM still stops the services this script starts
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.health_latency", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--n", type=int, default=50, help="health calls per phase (default 50)")
    parser.add_argument(
        "--hold-s", type=float, default=MAX_REQUEST_S,
        help=f"simulated length of one hold [s] (default {MAX_REQUEST_S:g}, the longest "
        "request the sim takes; the sim runs faster than real time)",
    )  # fmt: skip
    parser.add_argument(
        "--gap-s", type=float, default=0.1, help="pause between health calls [s] (default 0.1)"
    )
    args = parser.parse_args(argv)
    if not 0 < args.hold_s <= MAX_REQUEST_S:
        parser.error(f"--hold-s must lie in (0, {MAX_REQUEST_S:g}] (the sim's limit)")
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", flush=True)
    logs = Path(tempfile.mkdtemp(prefix="torc-health-"))
    with Router(free_port()) as router:
        sup = Supervisor(CELL, router.endpoint, NS, logs)
        try:
            sup.start()
            sup.wait_ready(180.0)
            with Bus.connect(router.endpoint, "health-bench") as bus:
                q = bus.call(KEYS.endpoint(K.SIM, K.SIM_OBSERVE), m.ObserveRequest(),
                             m.Observation, 60.0).arm_q_rad  # fmt: skip
                quiet = idle(bus, args.n, args.gap_s)
                busy, runs = executing(bus, args.n, args.gap_s, args.hold_s, q)
        finally:
            sup.stop()
    print(f"health while idle:      {stats(quiet)}")
    print(f"health while executing: {stats(busy)}")
    for k, (result, round_s) in enumerate(runs.results):
        print(
            f"execute {k}: {result.sim_time_s:.1f} s simulated took {result.elapsed_s:.2f} s "
            f"in the sim, {round_s:.2f} s for the caller; reason {result.reason or 'none'!r}"
        )
    for error in runs.errors:
        print(f"execute FAILED: {error}")
    print(f"load average at end: {os.getloadavg()[0]:.2f}; sim log in {logs}")
    ok = [x for x in busy if x is not None]
    failed = len(ok) < len(busy) or any(x is None for x in quiet) or runs.errors or not ok
    return 1 if failed or np.percentile(ok, 90) > GOAL_MS else 0


if __name__ == "__main__":
    sys.exit(main())
