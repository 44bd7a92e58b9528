"""The paper's evaluation as pictures and a page: four plots and one HTML report per run.

The numbers come from `stats.py`. ORACLE plans from privileged simulator state, so it is
drawn as a reference line or grey, never as one of the methods.
Run as ``python -m services.bench.report RUN_DIR``.
"""

from __future__ import annotations

import argparse
import html
import sys
from collections import Counter
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure  # no pyplot: no backend, no global figure registry
from matplotlib.ticker import MaxNLocator

from protocol.errors import ConfigError
from services.bench.records import EpisodeRecord, load_records
from services.bench.stats import (
    COLUMNS,
    MISSING,
    ORACLE,
    ORACLE_NOTE,
    Interval,
    PolicySummary,
    by_policy,
    markdown_table,
    policy_label,
    summarize,
    summary_rows,
)


def _tick(policy: str) -> str:
    return f"{policy}\n(reference)" if policy == ORACLE else policy


def _figure(title: str, ylabel: str) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(7.0, 4.2), dpi=100, layout="constrained")
    ax = fig.subplots()
    ax.set_title(title)
    ax.set_xlabel("policy")
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    return fig, ax


def _rate_bars(ax: Axes, bars: Sequence[tuple[str, float, Interval]]) -> None:
    """One bar per (policy, rate, ci95) in [%], its 95 % interval and its value above it."""
    for i, (policy, rate, (lo, hi)) in enumerate(bars):
        color = "0.7" if policy == ORACLE else f"C{i}"
        err = [[100 * (rate - lo)], [100 * (hi - rate)]]
        ax.bar(i, 100 * rate, yerr=err, capsize=5, color=color)
        ax.text(i, 100 * hi + 1.5, f"{100 * rate:.0f}%", ha="center", va="bottom")
    ax.set_xticks(range(len(bars)), [_tick(p) for p, _, _ in bars])
    ax.set_ylim(0, 110)


def plot_success_rate(records: Sequence[EpisodeRecord], out_dir: Path) -> Path:
    """Success-rate bars with 95 % CI per policy, ORACLE as a dashed reference line."""
    summaries = summarize(records)
    fig, ax = _figure("Target retrieval success", "success rate [%]")
    _rate_bars(
        ax, [(s.policy, s.success_rate, s.success_ci95) for s in summaries if not s.is_oracle]
    )
    oracle = [s for s in summaries if s.is_oracle]
    if oracle:
        rate = 100 * oracle[0].success_rate
        ax.axhline(rate, ls="--", color="k", label="ORACLE (reference bound)")
        ax.legend(loc="best")
    return _save(fig, out_dir / "success_rate.png")


def plot_drop_rate(records: Sequence[EpisodeRecord], out_dir: Path) -> Path:
    """Share of episodes with a non-target drop per policy, with 95 % CI."""
    summaries = summarize(records)
    fig, ax = _figure("Episodes with a non-target object dropped", "drop rate [%]")
    _rate_bars(ax, [(s.policy, s.drop_rate, s.drop_ci95) for s in summaries])
    return _save(fig, out_dir / "drop_rate.png")


def _boxes(ax: Axes, data: dict[str, list[float]]) -> None:
    ax.boxplot(list(data.values()), tick_labels=[_tick(p) for p in data])


def plot_picks(records: Sequence[EpisodeRecord], out_dir: Path) -> Path:
    """Picks of successful episodes per policy (ORACLE as reference), box plot."""
    fig, ax = _figure("Picks per successful episode", "picks [count]")
    won = {p: [float(r.picks) for r in eps if r.success] for p, eps in by_policy(records).items()}
    won = {p: v for p, v in won.items() if v}  # a policy without a success has no box
    if won:
        _boxes(ax, won)
    else:
        ax.text(0.5, 0.5, "no successful episodes", ha="center", transform=ax.transAxes)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    return _save(fig, out_dir / "picks.png")


def plot_compute_time(records: Sequence[EpisodeRecord], out_dir: Path) -> Path:
    """Computation time per episode per policy, box plot; log axis past two decades."""
    fig, ax = _figure("Computation time per episode", "computation time [s]")
    data = {p: [r.compute_s for r in eps] for p, eps in by_policy(records).items()}
    _boxes(ax, data)
    positive = [v for vs in data.values() for v in vs if v > 0]
    if positive and max(positive) / min(positive) > 100:
        ax.set_yscale("log")
    return _save(fig, out_dir / "compute_time.png")


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)  # a bare Figure is freed with its last reference: nothing to close
    return path


PLOTS = (
    (
        plot_success_rate,
        "Success rate per policy with Wilson 95 % intervals; the dashed line is ORACLE.",
    ),
    (plot_picks, "Picks per successful episode (box: quartiles, whiskers: 1.5 IQR)."),
    (plot_compute_time, "Computation time per episode (perception, grasp, policy, motion) [s]."),
    (plot_drop_rate, "Share of episodes in which a non-target object fell off the table."),
)
CSS = (
    "body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em}"
    "table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:.3em .6em}"
    "th{background:#f0f0f0}td{text-align:right}td:first-child{text-align:left}"
    "tr.reference{background:#f6f6f6;font-style:italic}figure{display:inline-block;margin:1em}"
)


def _html_table(
    header: Sequence[str], rows: Sequence[Sequence[str]], reference: Sequence[bool] = ()
) -> str:
    """A table of escaped cells; rows flagged in `reference` (ORACLE) carry that class."""
    out = ["<table>", "<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"]
    flags = list(reference) or [False] * len(rows)
    for row, ref in zip(rows, flags, strict=True):
        cells = "".join(f"<td>{html.escape(c)}</td>" for c in row)
        out.append(f'<tr class="reference">{cells}</tr>' if ref else f"<tr>{cells}</tr>")
    return "\n".join([*out, "</table>"])


def _run_facts(records: Sequence[EpisodeRecord], summaries: Sequence[PolicySummary]) -> list[str]:
    trials = sorted(Counter((r.scene, r.policy) for r in records).values())
    per_cell = str(trials[0]) if trials[0] == trials[-1] else f"{trials[0]}–{trials[-1]}"
    versions = {tuple(sorted(r.versions.items())) for r in records}
    return [
        f"episodes: {len(records)}",
        f"scenes: {len({r.scene for r in records})}",
        f"policies: {len(summaries)} ({', '.join(s.policy for s in summaries)})",
        f"trials per scene per policy: {per_cell}",
        *(
            "versions: " + (", ".join(f"{k}={v}" for k, v in vs) or "(none recorded)")
            for vs in sorted(versions)
        ),
        f"generated: {datetime.now(UTC).isoformat(timespec='seconds')}",
    ]


def _scene_rows(records: Sequence[EpisodeRecord], policies: Sequence[str]) -> list[list[str]]:
    """Per scene: ORACLE's pick count, then per policy "successes/episodes · median picks"."""
    rows = []
    for scene in dict.fromkeys(r.scene for r in records):
        here = [r for r in records if r.scene == scene]
        known = sorted({r.oracle_picks for r in here if r.oracle_picks is not None})
        row = [scene, ", ".join(map(str, known)) or MISSING]
        for policy in policies:
            eps = [r for r in here if r.policy == policy]
            won = [r.picks for r in eps if r.success]
            median = f"{np.median(won):g}" if won else MISSING
            row.append(f"{len(won)}/{len(eps)} · {median}" if eps else MISSING)
        rows.append(row)
    return rows


def write_report(
    records: Sequence[EpisodeRecord],
    out_dir: Path,
    title: str = "torc benchmark",
    notes: list[str] | None = None,
) -> Path:
    """Write the four plots and `report.html` into `out_dir`.

    Args:
        records: the episodes of one run.
        out_dir: folder for the report (created if missing); images sit beside the page.
        title: page title.
        notes: free lines listed at the end of the page (setup, caveats).

    Returns:
        The path of `report.html`.

    Raises:
        ValueError: `records` is empty.
    """
    summaries = summarize(records)
    out_dir.mkdir(parents=True, exist_ok=True)
    oracle = [s.is_oracle for s in summaries]
    reasons = list(dict.fromkeys(k for s in summaries for k in s.reasons))
    services = sorted({k for s in summaries for k in s.service_per_step_s})
    esc = html.escape
    parts = [
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{esc(title)}</title>",
        f"<style>{CSS}</style></head><body>\n<h1>{esc(title)}</h1>",
        "<ul>" + "".join(f"<li>{esc(f)}</li>" for f in _run_facts(records, summaries)) + "</ul>",
        "<h2>Summary</h2>",
        _html_table(COLUMNS, summary_rows(summaries), oracle),
        f"<p>Picks are counted over successful episodes only. {esc(ORACLE_NOTE)}</p>",
        "<h2>End reasons</h2>",
        _html_table(
            ["policy", *reasons],
            [[policy_label(s)] + [str(s.reasons.get(k, 0)) for k in reasons] for s in summaries],
            oracle,
        ),
        "<h2>Time per step and service [s]</h2>",
        _html_table(
            ["policy", *services],
            [
                [policy_label(s)] + [f"{s.service_per_step_s.get(k, 0.0):.2f}" for k in services]
                for s in summaries
            ],
            oracle,
        ),
        "<p>Mean wall time per step; sim renders and plays the motion back (execution), "
        "the others are computation.</p>",
        "<h2>Figures</h2>",
    ]
    for plot, caption in PLOTS:
        name = plot(records, out_dir).name
        parts.append(
            f"<figure><img src='{esc(name)}' alt='{esc(caption)}'>"
            f"<figcaption>{esc(caption)}</figcaption></figure>"
        )
    parts += [
        "<h2>Per scene</h2>",
        "<p>Per policy: successes/episodes · median picks of the successful episodes.</p>",
        _html_table(
            ["scene", "ORACLE picks", *(policy_label(s) for s in summaries)],
            _scene_rows(records, [s.policy for s in summaries]),
        ),
    ]
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul>")
    path = out_dir / "report.html"
    path.write_text("\n".join([*parts, "</body></html>\n"]), encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    """Report on RUN_DIR/episodes.jsonl; 2 if it is missing, empty or malformed."""
    parser = argparse.ArgumentParser(
        prog="python -m services.bench.report",
        description="Turn a benchmark run's episodes.jsonl into a summary table, four PNG "
        "plots and report.html, all written into the run folder.",
    )
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="folder with episodes.jsonl")
    parser.add_argument("--title", default="torc benchmark", help="page title")
    parser.add_argument(
        "--note", action="append", default=[], help="a line for the page's notes (repeat for more)"
    )
    args = parser.parse_args(argv)
    path = args.run_dir / "episodes.jsonl"
    if not path.is_file():
        print(f"no episodes file at {path} (is RUN_DIR a benchmark run folder?)", file=sys.stderr)
        return 2
    try:
        records = load_records(path)
        summaries = summarize(records)
    except (ConfigError, ValueError) as exc:
        print(f"cannot report on {path}: {exc}", file=sys.stderr)
        return 2
    print(markdown_table(summaries))
    print(write_report(records, args.run_dir, title=args.title, notes=args.note))
    return 0


if __name__ == "__main__":
    sys.exit(main())
