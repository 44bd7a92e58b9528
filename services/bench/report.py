"""The paper's evaluation as one HTML page per run, and the CLI that writes it.

The numbers come from `stats.py` and `paired.py`, the figures from `plots.py`. ORACLE plans
from privileged simulator state, so its rows are grey and labelled a reference bound.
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

from protocol.errors import ConfigError
from services.bench.bootstrap import RESAMPLES, SEED
from services.bench.paired import (
    COMPARISON_COLUMNS,
    COMPARISON_NOTE,
    PairedComparison,
    compare_all,
    comparison_rows,
)
from services.bench.plots import (
    plot_compute_time,
    plot_drop_rate,
    plot_picks,
    plot_picks_over_oracle,
    plot_success_rate,
)
from services.bench.records import EpisodeRecord, load_records
from services.bench.stats import (
    COLUMNS,
    HARM_COLUMNS,
    INTERVAL_NOTE,
    MISSING,
    ORACLE,
    ORACLE_NOTE,
    PolicySummary,
    harm_rows,
    markdown,
    markdown_table,
    policy_label,
    summarize,
    summary_rows,
)
from services.bench.vlm_usage import VLM_COLUMNS, VLM_NOTE, vlm_rows, vlm_summaries

CAPTIONS = {
    "success": "Success rate per policy with scene-bootstrap 95 % intervals. The hatched bar "
    "right of the divider is ORACLE, a privileged bound; the dash-dotted line, when HUMAN "
    "episodes exist, is the human experts' rate.",
    "picks": "Picks per successful episode: violin, median (bar) and every episode (dot).",
    "compute": "Computation time per episode (perception, grasp, policy, motion) [s]. It is "
    "wall-clock time, so machine load (parallel cells, other jobs) inflates it.",
    "drops": "Share of episodes in which a non-target object fell off the table, with "
    "scene-bootstrap 95 % intervals; ORACLE hatched, HUMAN (if any) the dash-dotted line.",
    "excess": "Mean picks over ORACLE's per scene (successful episodes), scenes ordered by "
    "ORACLE's pick count (in brackets); 0 is ORACLE.",
}
CSS = (
    "body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em}"
    "table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:.3em .6em}"
    "th{background:#f0f0f0}td{text-align:right}td:first-child{text-align:left}"
    "tr.reference{background:#f6f6f6;font-style:italic}"
    ".figures{display:flex;flex-wrap:wrap;gap:1em}figure{flex:1 1 30em;margin:0}"
    "figure img{max-width:100%;height:auto}figcaption{font-size:.9em}"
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
    resamples: int = RESAMPLES,
    seed: int = SEED,
) -> Path:
    """Write the five plots and `report.html` into `out_dir`.

    Args:
        records: the episodes of one run.
        out_dir: folder for the report (created if missing); images sit beside the page.
        title: page title.
        notes: free lines listed at the end of the page (setup, caveats).
        resamples: scene-bootstrap draws for every interval and comparison.
        seed: bootstrap seed; the same records and seed give the same page.

    Returns:
        The path of `report.html`.

    Raises:
        ValueError: `records` is empty.
    """
    summaries = summarize(records, resamples, seed)
    comparisons = compare_all(records, resamples, seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    oracle = [s.is_oracle for s in summaries]
    reasons = list(dict.fromkeys(k for s in summaries for k in s.reasons))
    services = sorted({k for s in summaries for k in s.service_per_step_s})
    esc = html.escape
    facts = [
        *_run_facts(records, summaries),
        f"scene bootstrap: {resamples} resamples, seed {seed}",
    ]
    parts = [
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{esc(title)}</title>",
        f"<style>{CSS}</style></head><body>\n<h1>{esc(title)}</h1>",
        "<ul>" + "".join(f"<li>{esc(f)}</li>" for f in facts) + "</ul>",
        "<h2>Summary</h2>",
        _html_table(COLUMNS, summary_rows(summaries), oracle),
        f"<p>{esc(INTERVAL_NOTE)}</p>",
        f"<p>Picks are counted over successful episodes only. {esc(ORACLE_NOTE)}</p>",
        *_figures_section(records, summaries, out_dir),
        "<h2>Drops and disturbances</h2>",
        _html_table(HARM_COLUMNS, harm_rows(summaries), oracle),
        "<p>A drop is a non-target object that fell off the table; a disturbance is a (step, "
        "object) event in which an object other than the picked one moved more than the "
        "simulator's threshold. Disturbances are a dash for records that did not measure them "
        "(schema torc.bench.episode/1).</p>",
        "<h2>Paired comparisons</h2>",
        *_comparison_section(comparisons),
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
        *_vlm_section(records),
    ]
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


def _figures_section(
    records: Sequence[EpisodeRecord], summaries: Sequence[PolicySummary], out_dir: Path
) -> list[str]:
    """The plots, written into `out_dir`, in the paper's pairs side by side."""
    rows = [
        ("Fig. 9: success and picks", [
            (plot_success_rate(summaries, out_dir), CAPTIONS["success"]),
            (plot_picks(records, out_dir), CAPTIONS["picks"]),
        ]),
        ("Fig. 10: computation time and drops", [
            (plot_compute_time(records, out_dir), CAPTIONS["compute"]),
            (plot_drop_rate(summaries, out_dir), CAPTIONS["drops"]),
        ]),
        ("Picks over ORACLE per scene", [
            (plot_picks_over_oracle(records, out_dir), CAPTIONS["excess"]),
        ]),
    ]  # fmt: skip
    out = ["<h2>Figures</h2>"]
    for heading, figures in rows:
        out.append(f"<h3>{html.escape(heading)}</h3><div class='figures'>")
        out += [
            f"<figure><img src='{html.escape(path.name)}' alt='{html.escape(caption)}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            for path, caption in figures
        ]
        out.append("</div>")
    return out


def _comparison_section(comparisons: Sequence[PairedComparison]) -> list[str]:
    """The paired-comparison table and its note; ORACLE's pairs are grey."""
    if not comparisons:
        return ["<p>No two policies ran a common (scene, trial): nothing to pair.</p>"]
    reference = [ORACLE in (c.policy, c.baseline) for c in comparisons]
    return [
        _html_table(COMPARISON_COLUMNS, comparison_rows(comparisons), reference),
        f"<p>{html.escape(COMPARISON_NOTE)}</p>",
    ]


def _vlm_section(records: Sequence[EpisodeRecord]) -> list[str]:
    """The VLM calls, tokens and latency per step of the policies that made VLM calls."""
    summaries = vlm_summaries(records)
    if not summaries:
        return []
    return [
        "<h2>VLM calls per step</h2>",
        _html_table(VLM_COLUMNS, vlm_rows(summaries)),
        f"<p>{html.escape(VLM_NOTE)}</p>",
    ]


def markdown_summary(
    records: Sequence[EpisodeRecord], resamples: int = RESAMPLES, seed: int = SEED
) -> str:
    """The tables the CLI prints: summary, drops and disturbances, paired comparisons, and
    the VLM calls per step when a policy made any."""
    tables = [markdown_table(summarize(records, resamples, seed))]
    comparisons = compare_all(records, resamples, seed)
    if comparisons:
        tables.append(markdown(COMPARISON_COLUMNS, comparison_rows(comparisons)))
    vlm = vlm_summaries(records)
    if vlm:
        tables.append(markdown(VLM_COLUMNS, vlm_rows(vlm)))
    return "\n\n".join(tables)


def main(argv: list[str] | None = None) -> int:
    """Report on RUN_DIR/episodes.jsonl; 2 if it is missing, empty or malformed."""
    parser = argparse.ArgumentParser(
        prog="python -m services.bench.report",
        description="Turn a benchmark run's episodes.jsonl into summary tables, five PNG "
        "plots and report.html, all written into the run folder.",
    )
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="folder with episodes.jsonl")
    parser.add_argument("--title", default="torc benchmark", help="page title")
    parser.add_argument(
        "--note", action="append", default=[], help="a line for the page's notes (repeat for more)"
    )
    parser.add_argument(
        "--resamples", type=int, default=RESAMPLES, help=f"bootstrap draws (default {RESAMPLES})"
    )
    parser.add_argument(
        "--seed", type=int, default=SEED, help=f"scene-bootstrap seed (default {SEED})"
    )
    args = parser.parse_args(argv)
    if args.resamples < 1:
        parser.error(f"--resamples must be >= 1, got {args.resamples}")
    path = args.run_dir / "episodes.jsonl"
    if not path.is_file():
        print(f"no episodes file at {path} (is RUN_DIR a benchmark run folder?)", file=sys.stderr)
        return 2
    try:
        records = load_records(path)
        tables = markdown_summary(records, args.resamples, args.seed)
    except (ConfigError, ValueError) as exc:
        print(f"cannot report on {path}: {exc}", file=sys.stderr)
        return 2
    print(tables)
    page = write_report(
        records, args.run_dir, args.title, args.note, resamples=args.resamples, seed=args.seed
    )
    print(page)
    return 0


if __name__ == "__main__":
    sys.exit(main())
