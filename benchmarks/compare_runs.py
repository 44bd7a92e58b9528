"""Two benchmark runs of the same policies, side by side: how a change moved the results.

Each run's policies are relabelled `<policy>@<label>`; the summary tables (Wilson and
scene-bootstrap intervals) and, per policy, the paired comparison of the runs on the
(scene, trial) episodes both ran (same seeds, so the same initial states when the
perturbation is the same) are printed as Markdown.

    .venv/bin/python -m benchmarks.compare_runs BEFORE_DIR AFTER_DIR \\
        [--labels before,after] [--policies random,oracle]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from services.bench.paired import COMPARISON_COLUMNS, compare, comparison_rows
from services.bench.records import load_records
from services.bench.stats import (
    COLUMNS,
    HARM_COLUMNS,
    harm_rows,
    markdown,
    summarize,
    summary_rows,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs=2, help="two results folders (episodes.jsonl)")
    parser.add_argument("--labels", default="before,after", help="names of the two runs")
    parser.add_argument("--policies", default=None, help="only these (comma-separated)")
    args = parser.parse_args(argv)
    labels = args.labels.split(",")
    if len(labels) != 2:
        parser.error("--labels needs two names")
    wanted = set(args.policies.split(",")) if args.policies else None
    runs = []
    for run, tag in zip(args.runs, labels, strict=True):
        records = [
            dataclasses.replace(r, policy=f"{r.policy}@{tag}")
            for r in load_records(run / "episodes.jsonl")
            if wanted is None or r.policy in wanted
        ]
        runs.append(records)
    print(f"runs: {labels[0]} = {args.runs[0]} ({len(runs[0])} episodes), "
          f"{labels[1]} = {args.runs[1]} ({len(runs[1])} episodes)\n")  # fmt: skip
    summaries = summarize(runs[0] + runs[1])
    print(markdown(COLUMNS, summary_rows(summaries)) + "\n")
    print(markdown(HARM_COLUMNS, harm_rows(summaries)) + "\n")
    policies = sorted(
        {r.policy.split("@")[0] for r in runs[0]} & {r.policy.split("@")[0] for r in runs[1]}
    )
    comparisons = [
        compare([r for r in runs[1] if r.policy == f"{p}@{labels[1]}"],
                [r for r in runs[0] if r.policy == f"{p}@{labels[0]}"])
        for p in policies
    ]  # fmt: skip
    print(markdown(COMPARISON_COLUMNS, comparison_rows(comparisons)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
