"""Demo episodes of a baseline commit and of this tree, side by side on the same machine.

Checks the baseline out as a git worktree under `out/baseline/<commit>` (once), then runs
``benchmarks.demo_episodes`` in the baseline tree and in this one, alternating (the tree
that goes first changes each round), `--rounds` times each, with the same scene, policy and
seeds, and prints the mean step time and the mean time per step of each service for both,
with the ratio baseline / this tree. Both trees run on this checkout's virtual environment
(the baseline's imports come first from its own tree). Each service runs as its own process,
as in `torc demo`.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.episode_speed --baseline 83c0e26``.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_STEP = re.compile(r"step ([0-9.]+) s over (\d+) steps")
_SERVICE = re.compile(r"(\w+) ([0-9.]+) s")


def _worktree(rev: str) -> Path:
    """The checkout of commit `rev` under `out/baseline/<its hash>` (made on first use):
    a branch name or `HEAD~1` resolves to its commit first, so a reused checkout is never
    another commit's."""
    resolved = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
        capture_output=True, text=True,
    )  # fmt: skip
    if resolved.returncode != 0:
        raise SystemExit(f"{rev!r} is not a commit of {ROOT}")
    commit = resolved.stdout.strip()
    path = ROOT / "out" / "baseline" / commit[:7]
    if not (path / "benchmarks" / "demo_episodes.py").exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", "--force", str(path), commit],
            check=True,
        )
    head = subprocess.run(
        ["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    if head != commit:
        raise SystemExit(f"{path} holds {head[:7]}, not {commit[:7]}: remove it to check out {rev}")
    return path


def _run(tree: Path, args: argparse.Namespace) -> tuple[float, dict[str, float], str]:
    """(mean step [s], mean seconds per step by service, summary line) of one run."""
    env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cmd = [
        sys.executable, "-m", "benchmarks.demo_episodes", "--seeds", str(args.seeds),
        "--scene", args.scene, "--policy", args.policy,
    ]  # fmt: skip
    if tree == ROOT and args.grasp_processes > 1:  # the baseline may not have the flag
        cmd += ["--grasp-processes", str(args.grasp_processes)]
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=7200)
    if out.returncode != 0:
        raise SystemExit(f"{tree}: demo_episodes failed:\n{out.stdout[-2000:]}{out.stderr[-2000:]}")
    lines = out.stdout.splitlines()
    summary = next(line for line in lines if line.startswith("success "))
    match = _STEP.search(summary)
    if match is None:
        raise SystemExit(f"{tree}: no step time in {summary!r}")
    services_line = next(line for line in lines if line.startswith("mean time per step"))
    services = {k: float(v) for k, v in _SERVICE.findall(services_line.split(":", 1)[1])}
    return float(match.group(1)), services, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="83c0e26", help="git revision (default 83c0e26)")
    parser.add_argument("--seeds", type=int, default=3, help="episodes per run, seeds 0..N-1")
    parser.add_argument("--rounds", type=int, default=1, help="alternating runs of each tree")
    parser.add_argument("--scene", default="demo", help="scene (default demo)")
    parser.add_argument("--policy", default="random", help="policy both trees have")
    parser.add_argument(
        "--grasp-processes", type=int, default=1, help="this tree's grasp --processes (1)"
    )
    args = parser.parse_args()
    load_start = os.getloadavg()[0]
    trees = {"baseline": _worktree(args.baseline), "this tree": ROOT}
    steps: dict[str, list[float]] = defaultdict(list)
    services: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in range(args.rounds):
        order = list(trees.items())  # the trees take turns at going first
        for name, tree in order if r % 2 == 0 else order[::-1]:
            step_s, by_service, summary = _run(tree, args)
            steps[name].append(step_s)
            for k, v in by_service.items():
                services[name][k].append(v)
            print(f"round {r + 1} {name}: {summary.split('; service logs')[0]}", flush=True)
    base, new = "baseline", "this tree"
    print(f"\n{'per step [s]':<14}{'baseline':>10}{'this tree':>11}{'ratio':>8}")
    rows = [("step", steps[base], steps[new])] + [
        (k, services[base][k], services[new].get(k, [0.0])) for k in sorted(services[base])
    ]
    for label, b, n in rows:
        b_mean, n_mean = statistics.mean(b), statistics.mean(n)
        ratio = f"{b_mean / n_mean:.2f}x" if min(b_mean, n_mean) >= 0.005 else "-"
        print(f"{label:<14}{b_mean:>10.2f}{n_mean:>11.2f}{ratio:>8}")
    print(f"baseline {args.baseline}, scene {args.scene}, policy {args.policy}, "
          f"{args.seeds} seeds x {args.rounds} rounds, this tree's grasp processes "
          f"{args.grasp_processes}; load {load_start:.1f} at start, "
          f"{os.getloadavg()[0]:.1f} at end")  # fmt: skip


if __name__ == "__main__":
    main()
