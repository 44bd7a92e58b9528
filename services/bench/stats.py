"""Per-policy statistics of benchmark episodes, and the summary table the report and CLI print.

Rates carry Wilson 95 % score intervals; pick counts are compared over successful episodes
only (a failed episode's picks say how far it got, not what retrieval cost). ORACLE plans
from privileged simulator state, so it comes last and is labelled a reference bound.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from services.bench.records import EpisodeRecord

ORACLE = "oracle"
Z95 = 1.959963984540054  # two-sided 95 % normal quantile
MISSING = "–"
COLUMNS = (
    "policy",
    "episodes",
    "success [95% CI]",
    "picks median [IQR]",
    "picks over ORACLE (mean)",
    "compute s/episode median [IQR]",
    "compute s/step mean",
    "drop rate [95% CI]",
    "drops/episode",
    "wall s/episode (mean)",
)
ORACLE_NOTE = (
    "ORACLE plans with privileged simulator state and is an upper reference bound, not a method."
)
Interval = tuple[float, float]


@dataclass(frozen=True)
class PolicySummary:
    """The evaluation of one policy; times in [s], rates as shares in [0, 1].

    Attributes:
        policy: policy name.
        episodes: episodes run.
        scenes: distinct scenes among them.
        successes: episodes whose target ended in the bin.
        success_rate: successes / episodes.
        success_ci95: Wilson 95 % interval of the success rate.
        picks_median: median picks of successful episodes (None without a success).
        picks_iqr: (25 %, 75 %) quantiles of those picks (None without a success).
        excess_picks_mean: mean of picks - oracle_picks over successful episodes whose scene
            has a known ORACLE pick count (None if there are none).
        compute_s_median: median computation time per episode [s].
        compute_s_iqr: (25 %, 75 %) quantiles of computation time per episode [s].
        compute_per_step_s_mean: mean computation time per step over all steps [s]
            (None if no episode made a step).
        drop_rate: share of episodes with at least one non-target drop.
        drop_ci95: Wilson 95 % interval of the drop rate.
        drops_mean: mean non-target drops per episode.
        episode_s_mean: mean wall time per episode [s].
        reasons: episodes per end reason.
        service_per_step_s: service -> mean wall time per recorded step [s] (a service
            not called in a step counts 0 there).
    """

    policy: str
    episodes: int
    scenes: int
    successes: int
    success_rate: float
    success_ci95: Interval
    picks_median: float | None
    picks_iqr: Interval | None
    excess_picks_mean: float | None
    compute_s_median: float
    compute_s_iqr: Interval
    compute_per_step_s_mean: float | None
    drop_rate: float
    drop_ci95: Interval
    drops_mean: float
    episode_s_mean: float
    reasons: dict[str, int]
    service_per_step_s: dict[str, float]

    @property
    def is_oracle(self) -> bool:
        return self.policy == ORACLE


def wilson_ci95(successes: int, n: int) -> Interval:
    """Wilson score 95 % interval of a binomial share (8 of 10 -> (0.490, 0.943))."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p, z2 = successes / n, Z95**2
    center = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z95 / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo = 0.0 if successes == 0 else center - half  # 0 and 1 exactly: rounding would miss them
    hi = 1.0 if successes == n else center + half
    return (lo, hi)


def _quartiles(values: Sequence[float]) -> Interval:
    q25, q75 = np.quantile(np.asarray(values, dtype=float), [0.25, 0.75])
    return (float(q25), float(q75))


def by_policy(records: Sequence[EpisodeRecord]) -> dict[str, list[EpisodeRecord]]:
    """Records per policy, in order of first appearance with ORACLE last."""
    if not records:
        raise ValueError("no episodes to report")
    groups: dict[str, list[EpisodeRecord]] = {}
    for r in records:
        groups.setdefault(r.policy, []).append(r)
    if ORACLE in groups:
        groups[ORACLE] = groups.pop(ORACLE)
    return groups


def _summarize_one(policy: str, episodes: list[EpisodeRecord]) -> PolicySummary:
    n = len(episodes)
    successes = sum(r.success for r in episodes)
    won_picks = [r.picks for r in episodes if r.success]
    excess = [
        r.picks - r.oracle_picks for r in episodes if r.success and r.oracle_picks is not None
    ]
    compute_s = [r.compute_s for r in episodes]
    step_compute_s = [s.compute_s for r in episodes for s in r.steps]
    dropped = sum(r.drops > 0 for r in episodes)
    return PolicySummary(
        policy=policy,
        episodes=n,
        scenes=len({r.scene for r in episodes}),
        successes=successes,
        success_rate=successes / n,
        success_ci95=wilson_ci95(successes, n),
        picks_median=float(np.median(won_picks)) if won_picks else None,
        picks_iqr=_quartiles(won_picks) if won_picks else None,
        excess_picks_mean=float(np.mean(excess)) if excess else None,
        compute_s_median=float(np.median(compute_s)),
        compute_s_iqr=_quartiles(compute_s),
        compute_per_step_s_mean=float(np.mean(step_compute_s)) if step_compute_s else None,
        drop_rate=dropped / n,
        drop_ci95=wilson_ci95(dropped, n),
        drops_mean=float(np.mean([r.drops for r in episodes])),
        episode_s_mean=float(np.mean([r.episode_s for r in episodes])),
        reasons=dict(Counter(r.reason for r in episodes)),
        service_per_step_s=_per_step(episodes),
    )


def _per_step(episodes: list[EpisodeRecord]) -> dict[str, float]:
    steps = [s for r in episodes for s in r.steps]
    names = sorted({k for s in steps for k in s.service_s})
    return {k: float(np.mean([s.service_s.get(k, 0.0) for s in steps])) for k in names}


def summarize(records: Sequence[EpisodeRecord]) -> list[PolicySummary]:
    """One summary per policy, in order of first appearance, ORACLE last.

    Raises:
        ValueError: `records` is empty.
    """
    return [_summarize_one(p, eps) for p, eps in by_policy(records).items()]


def policy_label(summary: PolicySummary) -> str:
    return f"{summary.policy} (reference bound)" if summary.is_oracle else summary.policy


def _rate(rate: float, ci: Interval) -> str:
    return f"{100 * rate:.1f}% [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def _spread(median: float | None, iqr: Interval | None, spec: str) -> str:
    if median is None or iqr is None:
        return MISSING
    return f"{median:{spec}} [{iqr[0]:{spec}}, {iqr[1]:{spec}}]"


def _opt(value: float | None, spec: str) -> str:
    return MISSING if value is None else f"{value:{spec}}"


def summary_rows(summaries: Sequence[PolicySummary]) -> list[list[str]]:
    """The cells of the summary table, one row per policy, in `COLUMNS` order."""
    return [
        [
            policy_label(s),
            str(s.episodes),
            _rate(s.success_rate, s.success_ci95),
            _spread(s.picks_median, s.picks_iqr, "g"),
            _opt(s.excess_picks_mean, "+.1f"),
            _spread(s.compute_s_median, s.compute_s_iqr, ".3g"),
            _opt(s.compute_per_step_s_mean, ".3g"),
            _rate(s.drop_rate, s.drop_ci95),
            f"{s.drops_mean:.2f}",
            f"{s.episode_s_mean:.1f}",
        ]
        for s in summaries
    ]


def markdown_table(summaries: Sequence[PolicySummary]) -> str:
    """The summary as one GitHub-markdown table (see `COLUMNS`)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(row) + " |" for row in summary_rows(summaries)]
    return "\n".join(lines)
