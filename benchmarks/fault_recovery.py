"""Kill -9 each service during an episode, and the router under a running cell; print what
happened and how long recovery took.

For every service of a lean cell (sim, perception, grasp, motion, policy/random) and each of
`--rounds` rounds: start an episode on `--scene`, SIGKILL the service (its whole process
group) once the first step event arrives, and wait for the episode's result. Every episode
must complete or end with a reason, and none may report a success the simulator's state
does not confirm (the target in the bin). Recovery = SIGKILL to the restarted service's
first health reply.

Then the router: a cell on a router run as its own process (`torc router`); SIGKILL it,
start it again on the same port, and time (a) the new router's start to its port accepting
connections and (b) the restart to every service answering health again.

    MUJOCO_GL=egl python -m benchmarks.fault_recovery [--rounds 3] [--scene demo]

Figures depend on the machine's load: the script prints `os.getloadavg()` at start and end.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import TorcError
from services.launch.manifest import lean_cell
from services.launch.status import service_status
from services.launch.supervisor import REPO_ROOT, Supervisor, sigterm_exits

NS = "faults"
KILLED = ("sim", "perception", "grasp", "motion", "policy/random")
CELL = lean_cell("fault_recovery", planner_args=("--no-snapshots",))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def all_healthy(bus: Bus, expected: int) -> bool:
    rows = service_status(bus, NS, timeout_s=0.5)
    return len(rows) >= expected and all(r.error is None for r in rows)


def wait_healthy(bus: Bus, expected: int, timeout_s: float) -> float:
    """Seconds until `expected` services answer health; raises TimeoutError."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if all_healthy(bus, expected):
            return time.monotonic() - t0
        time.sleep(0.1)
    raise TimeoutError(f"services not healthy within {timeout_s:.0f} s")


def health_back(bus: Bus, service: str, since: float, timeout_s: float = 60.0) -> float:
    """Seconds from `since` to the first health reply of `service` from a new process."""
    key = K.Keys(NS).endpoint(service, K.HEALTH)
    while time.monotonic() - since < timeout_s:
        try:
            bus.call(key, m.HealthRequest(), m.HealthReply, 0.5)
            return time.monotonic() - since
        except TorcError:
            time.sleep(0.05)
    return float("nan")


def kill_during_episodes(bus: Bus, sup: Supervisor, scene: str, rounds: int) -> list[dict]:
    keys = K.Keys(NS)
    first_step = threading.Event()
    bus.subscribe(keys.events(), m.StepEvent, lambda _e: first_step.set())
    rows = []
    for service in KILLED:
        for r in range(rounds):
            wait_healthy(bus, len(CELL.services), 120.0)
            first_step.clear()
            box: dict[str, object] = {}

            def run(box=box, r=r, service=service) -> None:
                request = m.EpisodeRequest(
                    scene=scene, policy="random", seed=r, max_picks=10,
                    episode_id=f"kill-{service.replace('/', '-')}-{r}",
                )  # fmt: skip
                try:
                    box["result"] = bus.call(
                        keys.endpoint(K.PLANNER, K.PLANNER_RUN), request, m.EpisodeResult, 900.0
                    )
                except TorcError as exc:
                    box["error"] = str(exc)

            episode = threading.Thread(target=run)
            episode.start()
            if not first_step.wait(300.0):
                raise TimeoutError("no step event within 300 s")
            killed_at = time.monotonic()
            sup.kill(service)
            recovery_s = health_back(bus, service, killed_at)
            episode.join()
            result = box.get("result")
            row = {"service": service, "round": r, "recovery_s": recovery_s}
            if isinstance(result, m.EpisodeResult):
                state = bus.call(
                    keys.endpoint(K.SIM, K.SIM_STATE), m.SimStateRequest(), m.SimState, 10.0
                )
                info = bus.call(
                    keys.endpoint(K.SIM, K.SIM_EPISODE), m.EpisodeInfoRequest(), m.EpisodeInfo, 10.0
                )
                confirmed = info.target_id in state.in_bin_ids
                row |= {
                    "reason": result.reason, "success": result.success, "detail": result.detail,
                    "wrong_success": result.success and not confirmed,
                }  # fmt: skip
            else:
                row |= {"reason": "call failed", "success": False, "detail": box.get("error", "")}
                row["wrong_success"] = False
            rows.append(row)
            print(
                f"kill {service:14s} round {r}: {row['reason']} ({str(row['detail'])[:70]}); "
                f"back in {recovery_s:.1f} s" + ("  WRONG SUCCESS" if row["wrong_success"] else ""),
                flush=True,
            )
    return rows


def start_router(port: int) -> tuple[subprocess.Popen, float]:
    """`torc router` on `port` as its own process; (process, seconds to accept TCP)."""
    t0 = time.monotonic()
    cmd = [
        sys.executable,
        "-m",
        "services.launch.cli",
        "router",
        "--listen",
        f"tcp/127.0.0.1:{port}",
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    while time.monotonic() - t0 < 60.0:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return proc, time.monotonic() - t0
        except OSError:
            time.sleep(0.02)
    raise TimeoutError("router did not listen within 60 s")


def router_restarts(rounds: int, logs: Path) -> list[tuple[float, float]]:
    port = free_port()
    router, _ = start_router(port)
    endpoint = f"tcp/127.0.0.1:{port}"
    sup = Supervisor(CELL, endpoint, NS, logs)
    out = []
    try:
        sup.start()
        sup.wait_ready(180.0)
        for r in range(rounds):
            os.killpg(router.pid, signal.SIGKILL)
            router.wait()
            t0 = time.monotonic()
            router, listen_s = start_router(port)
            with Bus.connect(endpoint, "fault-bench") as bus:
                healthy_s = time.monotonic() - t0 + wait_healthy(bus, len(CELL.services), 120.0)
            out.append((listen_s, healthy_s))
            print(f"router restart {r}: listening after {listen_s:.2f} s, every service "
                  f"healthy after {healthy_s:.2f} s", flush=True)  # fmt: skip
    finally:
        sup.stop()
        os.killpg(router.pid, signal.SIGKILL)
    return out


def main(argv: list[str] | None = None) -> int:
    sigterm_exits()  # a SIGTERM still stops the services this script starts
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.fault_recovery", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--rounds", type=int, default=3, help="kills per service (default 3)")
    parser.add_argument("--scene", default="demo", help="scene of the episodes (default demo)")
    parser.add_argument("--skip-services", action="store_true", help="only the router part")
    args = parser.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    logs = Path(tempfile.mkdtemp(prefix="torc-faults-"))
    rows: list[dict] = []
    if not args.skip_services:
        from protocol.router import Router

        with Router(free_port()) as router:
            sup = Supervisor(CELL, router.endpoint, NS, logs)
            try:
                sup.start()
                sup.wait_ready(180.0)
                with Bus.connect(router.endpoint, "fault-bench") as bus:
                    rows = kill_during_episodes(bus, sup, args.scene, args.rounds)
            finally:
                sup.stop()
    restarts = router_restarts(args.rounds, logs)
    print()
    if rows:
        wrong = sum(r["wrong_success"] for r in rows)
        print(f"{len(rows)} episodes with a service killed: {wrong} wrong successes")
        for service in KILLED:
            mine = [r for r in rows if r["service"] == service]
            reasons = ", ".join(sorted({str(r["reason"]) for r in mine}))
            rec = [r["recovery_s"] for r in mine]
            print(f"  {service:14s} recovery median {statistics.median(rec):.1f} s, max "
                  f"{max(rec):.1f} s; episodes ended: {reasons}")  # fmt: skip
    listen = [a for a, _ in restarts]
    healthy = [b for _, b in restarts]
    print(
        f"router: listening after median {statistics.median(listen):.2f} s "
        f"(max {max(listen):.2f}); every service healthy after median "
        f"{statistics.median(healthy):.2f} s (max {max(healthy):.2f})"
    )
    print(f"load average at end: {os.getloadavg()[0]:.1f}; service logs in {logs}")
    return 1 if any(r["wrong_success"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
