"""Bytes on the wire per step of a recorded episode, and what crosses between two hosts.

Reads a folder written by ``benchmarks.profile_episode --record DIR`` (every request and
reply of one episode as encoded bytes, ``NNNN-<service>-<endpoint>.req|.rep``, in call
order; a step starts at each sim observe) and prints, per endpoint, the calls per step and
the mean request and reply bytes per step, then the total per step through the router.
With ``--split`` (default: the shipped robot PC / GPU server manifests) it also prints the
bytes per step that cross between the hosts: the calls whose service runs on the other
host than the executive (the planner).

Run: ``.venv/bin/python -m benchmarks.bytes_per_step DIR [--split deploy/gpu_server.toml]``.
"""

from __future__ import annotations

import argparse
import re
from collections import defaultdict
from pathlib import Path

from services.launch.manifest import load_manifest

FILE = re.compile(r"^(\d{4})-(.+)-([a-z_]+)\.(req|rep)$")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="a profile_episode --record folder")
    parser.add_argument(
        "--split", type=Path, default=Path("deploy/gpu_server.toml"),
        help="manifest of the host without the planner (default deploy/gpu_server.toml)",
    )  # fmt: skip
    args = parser.parse_args()
    remote = {s.name.removeprefix("policy/") for s in load_manifest(args.split).services}
    sizes: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0])  # calls, req, rep
    steps = 0
    for path in sorted(args.dir.iterdir()):
        match = FILE.match(path.name)
        if match is None:
            continue
        _, service, endpoint, kind = match.groups()
        entry = sizes[(service, endpoint)]
        if kind == "req":
            entry[0] += 1
            entry[1] += path.stat().st_size
            steps += (service, endpoint) == ("sim", "observe")
        else:
            entry[2] += path.stat().st_size
    if steps == 0:
        raise SystemExit(f"no sim observe in {args.dir}: not a profile_episode --record folder")
    print(f"{args.dir}: {steps} steps")
    print(f"{'endpoint':24s} {'calls/step':>10s} {'request MB/step':>16s} {'reply MB/step':>14s}")
    total = crossing = 0.0
    for (service, endpoint), (calls, req, rep) in sorted(sizes.items()):
        per_step = (req + rep) / steps / 1e6
        total += per_step
        crossing += per_step if service in remote else 0.0
        print(f"{service + '/' + endpoint:24s} {calls / steps:10.2f} {req / steps / 1e6:16.3f} "
              f"{rep / steps / 1e6:14.3f}")  # fmt: skip
    print(f"total through the router: {total:.2f} MB per step")
    print(f"between the hosts of {args.split} and the planner's: {crossing:.2f} MB per step "
          f"(services there: {', '.join(sorted(remote))})")  # fmt: skip


if __name__ == "__main__":
    main()
