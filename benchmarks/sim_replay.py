"""The simulator's executions of a recorded episode: a baseline tree against this one.

Replays the simulator's requests recorded by ``benchmarks.profile_episode --record DIR``
(the reset, then every execute in order; observations are left out, as rendering changes no
state) in a fresh process per tree and round, the trees alternating (the one that goes first
changes each round), each on its own code (`services.sim.service.SimService` of that tree).
Prints each round's CPU seconds spent in the executions (process time: less moved by other
programs on a shared machine than wall time), their minimum and median per tree, the ratio
baseline / this tree, and whether both trees' executions ended in the same state bit for bit
(the final joints, simulated time, largest tracking error, objects held, binned, dropped and
disturbed, and the reason of each). An episode whose executions all ran to the end exercises
no abort; the tracking abort's rerun is checked by `tests/sim/test_trajectory.py`.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.sim_replay out/rec_demo --baseline REV``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from benchmarks.episode_speed import ROOT, _worktree

# Run in the tree under test (its imports first on the path): CPU time of the executions
# and a digest of their results.
_CHILD = r"""
import hashlib, json, sys, time
from pathlib import Path
import numpy as np
from protocol import codec
from services.sim.service import SimConfig, SimService

service = SimService(SimConfig())
routes = {ep.name: (ep.request, ep.handler) for ep in service.endpoints()}
digest, cpu_s, n = hashlib.sha256(), 0.0, 0
for path in sorted(Path(sys.argv[1]).glob("*-sim-*.req")):
    endpoint = path.stem.rsplit("-", 1)[-1]
    if endpoint not in ("reset", "execute"):
        continue
    request_type, handler = routes[endpoint]
    request = codec.decode(path.read_bytes(), request_type)
    t0 = time.process_time()
    reply = handler(request)
    if endpoint == "execute":
        cpu_s += time.process_time() - t0
        n += 1
        digest.update(np.asarray(reply.final_q_rad, float).tobytes())
        digest.update(repr((reply.sim_time_s, reply.max_tracking_error_rad,
                            reply.held_object_id, reply.in_bin_ids,
                            reply.dropped_ids, reply.disturbed_ids, reply.reason)).encode())
service.close()
print(json.dumps({"cpu_s": cpu_s, "executions": n, "digest": digest.hexdigest()}))
"""


def _run(tree: Path, recording: Path) -> dict:
    """One replay in a fresh process of `tree`: {cpu_s, executions, digest}."""
    env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cmd = [sys.executable, "-c", _CHILD, str(recording.resolve())]
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise SystemExit(f"{tree}: the replay failed:\n{out.stdout[-2000:]}{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path, help="directory written by profile_episode --record")
    parser.add_argument("--baseline", required=True, help="git revision to compare with")
    parser.add_argument("--rounds", type=int, default=5, help="alternating replays per tree")
    args = parser.parse_args()
    if not any(args.dir.glob("*-sim-execute.req")):
        raise SystemExit(f"no recorded sim executions in {args.dir}")
    trees = {"baseline": _worktree(args.baseline), "this tree": ROOT}
    cpu: dict[str, list[float]] = {name: [] for name in trees}
    digests: dict[str, set[str]] = {name: set() for name in trees}
    load = os.getloadavg()[0]
    for r in range(1, args.rounds + 1):
        order = list(trees.items())  # the trees take turns at going first
        for name, tree in order if r % 2 else order[::-1]:
            got = _run(tree, args.dir)
            cpu[name].append(got["cpu_s"])
            digests[name].add(got["digest"])
            print(f"round {r} {name}: {got['executions']} executions, "
                  f"{got['cpu_s']:.3f} s CPU", flush=True)  # fmt: skip
    for name, values in cpu.items():
        print(f"{name:<10} CPU s in executions: min {min(values):.3f}, "
              f"median {statistics.median(values):.3f}")  # fmt: skip
    base, this = cpu["baseline"], cpu["this tree"]
    print(f"ratio baseline / this tree: {min(base) / min(this):.2f}x (min), "
          f"{statistics.median(base) / statistics.median(this):.2f}x (median)")  # fmt: skip
    same = len(digests["baseline"]) == 1 and digests["baseline"] == digests["this tree"]
    print(f"same results bit for bit: {'yes' if same else 'NO'}")
    print(f"baseline {args.baseline}, {args.dir}, load {load:.1f} at start, "
          f"{os.getloadavg()[0]:.1f} at end")  # fmt: skip
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
