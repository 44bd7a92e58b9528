"""Each service's mean wall time per step over benchmark runs, runs side by side.

Reads the `episodes.jsonl` of each `torc bench` results folder (any record schema that
has per-step `service_s` and `step_s`, so a run of an older commit reads too) and prints,
per policy, the steps and the mean seconds per step of the whole step and of each service
(the wall time the executive waited on it: the bus included), then, for each run after
the first, the ratio first / that run. These are the issue's "means over the benchmark":
unlike `benchmarks.episode_speed`'s demo scene, every scene and policy of the runs counts,
each step once.

Run: ``.venv/bin/python -m benchmarks.service_time BASELINE_DIR AFTER_DIR
[--labels baseline,after]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path

SERVICES = ("grasp", "motion", "sim", "perception", "policy")


def step_times(folder: Path) -> dict[str, list[dict[str, float]]]:
    """Per policy: each step's {"step": s, <service>: s, ...} from `folder/episodes.jsonl`."""
    path = folder / "episodes.jsonl"
    if not path.is_file():
        raise SystemExit(f"{folder}: no episodes.jsonl (is it a `torc bench` results folder?)")
    out: dict[str, list[dict[str, float]]] = defaultdict(list)
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            episode = json.loads(line)
            for step in episode["steps"]:
                times = {k: float(v) for k, v in step["service_s"].items()}
                times["step"] = float(step["step_s"])
                out[str(episode["policy"])].append(times)
        except (ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"{path}:{n}: not an episode record with step times: {exc}") from exc
    return out


def means(steps: list[dict[str, float]]) -> dict[str, float]:
    """Mean seconds per step of the step and of each service (0 where it was not called)."""
    return {k: statistics.mean(s.get(k, 0.0) for s in steps) for k in ("step", *SERVICES)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="`torc bench` results folders")
    parser.add_argument("--labels", help="comma-separated names of the runs (default: folders)")
    args = parser.parse_args(argv)
    labels = args.labels.split(",") if args.labels else [p.name for p in args.runs]
    if len(labels) != len(args.runs):
        parser.error(f"{len(args.runs)} runs need {len(args.runs)} labels, got {len(labels)}")
    runs = [step_times(p) for p in args.runs]
    policies = sorted({p for run in runs for p in run}, key=lambda p: (p not in runs[0], p))
    columns = ("step", *SERVICES)
    print("| policy | run | episodes' steps | " + " | ".join(f"{c} s" for c in columns) + " |")
    print("|---|---|---|" + "---|" * len(columns))
    for policy in policies:
        first = means(runs[0][policy]) if runs[0].get(policy) else None
        for label, run in zip(labels, runs, strict=True):
            steps = run.get(policy)
            if not steps:
                continue
            row = means(steps)
            cells = []
            for c in columns:
                cell = f"{row[c]:.3f}"
                if first is not None and run is not runs[0] and row[c] > 0 and first[c] > 0:
                    cell += f" ({first[c] / row[c]:.2f}x)"
                cells.append(cell)
            print(f"| {policy} | {label} | {len(steps)} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
