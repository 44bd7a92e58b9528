"""How long `torc router` takes to listen, plain TCP and secured (TLS, logins, ACL).

Each round starts ``torc router --listen tcp/127.0.0.1:PORT`` as its own process (the
secured one with ``--secure DIR`` of a one-host ``torc secure init``), times it from the
process start to the first accepted TCP connection, and stops it; plain and secured rounds
alternate. Prints the median and max of each and the load average (the goal in issue 10:
under 1 s on an idle machine).

Run: ``.venv/bin/python -m benchmarks.router_start [--rounds 5]``.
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
import time
from pathlib import Path

from services.launch.secure import init
from services.launch.supervisor import REPO_ROOT
from tests.conftest import free_port

LISTEN_S = 60.0  # give up on a router that does not listen by then [s]


def listen_time(secure: Path | None) -> float:
    """Seconds from starting one `torc router` to its first accepted connection."""
    port = free_port()
    cmd = [sys.executable, "-m", "services.launch.cli", "router",
           "--listen", f"tcp/127.0.0.1:{port}"]  # fmt: skip
    if secure is not None:
        cmd += ["--secure", str(secure)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    try:
        while time.monotonic() - t0 < LISTEN_S:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                    return time.monotonic() - t0
            except OSError:
                time.sleep(0.01)
        raise TimeoutError(f"the router did not listen within {LISTEN_S:.0f} s")
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5, help="starts of each kind")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="torc-router-"))
    init(root, "robot-pc")
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    times: dict[str, list[float]] = {"plain": [], "secured": []}
    for _ in range(args.rounds):
        times["plain"].append(listen_time(None))
        times["secured"].append(listen_time(root / "robot-pc"))
    for kind, samples in times.items():
        print(f"{kind:8s} router listening after median {statistics.median(samples):.2f} s, "
              f"max {max(samples):.2f} s over {len(samples)} starts")  # fmt: skip
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
