"""Two benchmark runs of the same policies, side by side: how a change moved the results.

Each run's policies are relabelled `<policy>@<label>`; the summary tables (Wilson and
scene-bootstrap intervals) and, per policy, the paired comparison of the runs on the
(scene, trial) episodes both ran (same seeds, so the same initial states when the
perturbation is the same) are printed as Markdown. `--paired` keeps only the (scene,
policy, trial) episodes both runs hold, so that a run stopped early is summarised against
the same episodes of the other. A table counts each policy's steps by outcome (picked,
dropped on the way to the bin, missed, ...), and a last line says how many of the episodes
both runs hold went the same way (initial state, end, picks, drops, and each step's object
and outcome): all of them for a change meant to keep episodes identical, when both runs
were made on the same CPU (a further line says when they were not).

    .venv/bin/python -m benchmarks.compare_runs BEFORE_DIR AFTER_DIR \\
        [--labels before,after] [--policies random,oracle] [--paired]
"""

from __future__ import annotations

import argparse
import dataclasses
from collections import Counter, defaultdict
from pathlib import Path

from services.bench.paired import COMPARISON_COLUMNS, compare, comparison_rows
from services.bench.records import EpisodeRecord, load_records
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
    parser.add_argument("--paired", action="store_true", help="only the episodes both runs hold")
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
    if args.paired:
        both = set.intersection(*({_episode(r) for r in records} for records in runs))
        runs = [[r for r in records if _episode(r) in both] for records in runs]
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
    print(markdown(COMPARISON_COLUMNS, comparison_rows(comparisons)) + "\n")
    print(step_outcomes(runs[0] + runs[1]) + "\n")
    print(same_episodes(runs[0], runs[1]))
    machines = [_cpus(records) for records in runs]
    if machines[0] != machines[1]:
        print(
            f"the runs were made on different CPUs ({labels[0]}: {machines[0]}; {labels[1]}: "
            f"{machines[1]}): the same code and seed can go differently in a marginal step"
        )
    return 0


def _cpus(records: list[EpisodeRecord]) -> str:
    """The CPUs a run's records name (`services.bench.machine`), or "not recorded"."""
    return " + ".join(sorted({r.versions.get("cpu", "not recorded") for r in records}))


def same_episodes(first: list[EpisodeRecord], second: list[EpisodeRecord]) -> str:
    """How many of the episodes both runs hold went the same way, and the first that did not."""
    by_episode = {_episode(r): r for r in first}
    pairs = [(by_episode[_episode(r)], r) for r in second if _episode(r) in by_episode]
    differ = sorted(_episode(b) for a, b in pairs if _course(a) != _course(b))
    line = f"episodes that went the same way: {len(pairs) - len(differ)} of {len(pairs)}"
    if differ:
        more = f" and {len(differ) - 10} more" if len(differ) > 10 else ""
        line += "; differing: " + ", ".join(f"{s}/{p}/t{t}" for s, p, t in differ[:10]) + more
    return line


def _course(record: EpisodeRecord) -> tuple:
    """What an episode did, without its times: start, end, counts, each step's choice."""
    steps = tuple((s.object_id, s.outcome) for s in record.steps)
    return record.initial_state, record.reason, record.success, record.picks, record.drops, steps


def step_outcomes(records: list[EpisodeRecord]) -> str:
    """A Markdown table of each policy's steps by outcome: count and share of its steps."""
    counts: dict[str, Counter[str]] = defaultdict(Counter)
    for r in records:
        counts[r.policy].update(s.outcome for s in r.steps)
    outcomes = sorted({o for c in counts.values() for o in c})
    rows = []
    for policy, c in counts.items():
        n = sum(c.values())
        rows.append([policy, str(n)] + [f"{c[o]} ({100 * c[o] / n:.1f}%)" for o in outcomes])
    return markdown(["policy", "steps", *outcomes], rows)


def _episode(record: EpisodeRecord) -> tuple[str, str, int]:
    """(scene, policy without its run label, trial): the same episode in either run."""
    return record.scene, record.policy.split("@")[0], record.trial


if __name__ == "__main__":
    raise SystemExit(main())
