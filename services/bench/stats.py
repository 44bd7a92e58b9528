"""Per-policy statistics of benchmark episodes, and the summary tables the report and CLI print.

Rates carry two 95 % intervals: the Wilson score interval, which treats every episode as
independent, and the scene bootstrap (`bootstrap.py`), which resamples scenes and then
their trials and so respects that trials of one scene succeed or fail together. The
bootstrap one is the one to quote. Pick counts are compared over successful episodes only
(a failed episode's picks say how far it got, not what retrieval cost). ORACLE plans from
privileged simulator state, so it comes last and is labelled a reference bound.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from services.bench.bootstrap import RESAMPLES, SEED, Interval, SceneBootstrap
from services.bench.records import EpisodeRecord

ORACLE = "oracle"
Z95 = 1.959963984540054  # two-sided 95 % normal quantile
MISSING = "–"
WILSON = "95% CI Wilson, episodes as independent"
BOOT = "95% CI scene bootstrap"
COLUMNS = (
    "policy",
    "episodes",
    "scenes",
    "success",
    f"success {BOOT}",
    f"success {WILSON}",
    "picks median [IQR]",
    f"picks mean [{BOOT}]",
    "picks over ORACLE (mean)",
    "compute s/episode median [IQR]",
    "compute s/step mean",
    "wall s/episode (mean)",
)
HARM_COLUMNS = (
    "policy",
    "drop rate",
    f"drop rate {BOOT}",
    f"drop rate {WILSON}",
    f"drops/episode [{BOOT}]",
    "disturbed rate",
    f"disturbed rate {BOOT}",
    f"disturbed rate {WILSON}",
    f"disturbances/episode [{BOOT}]",
)
ORACLE_NOTE = (
    "ORACLE plans with privileged simulator state and is an upper reference bound, not a method."
)
INTERVAL_NOTE = (
    "Two 95 % intervals are given. Wilson's treats every episode as independent; but the "
    "trials of one scene share its layout and tend to succeed or fail together, so for a "
    "run of several trials per scene it is too narrow. The scene bootstrap resamples scenes "
    "with replacement, then the trials of each chosen scene, and takes the 2.5 % and 97.5 % "
    "quantiles: it follows how the episodes were sampled, and it is the interval to quote. "
    "One exception: at or next to 0 % or 100 % (no or very few events) the bootstrap "
    "interval shrinks towards a point, while Wilson's keeps a width; quote Wilson's bound "
    "there, knowing it is optimistic for clustered episodes."
)


@dataclass(frozen=True)
class PolicySummary:
    """The evaluation of one policy; times in [s], rates as shares in [0, 1].

    Attributes:
        policy: policy name.
        episodes: episodes run.
        scenes: distinct scenes among them.
        successes: episodes whose target ended in the bin.
        success_rate: successes / episodes.
        success_ci95: Wilson 95 % interval of the success rate (episodes as independent).
        success_boot95: scene-bootstrap 95 % interval of the success rate.
        picks_median: median picks of successful episodes (None without a success).
        picks_iqr: (25 %, 75 %) quantiles of those picks (None without a success).
        picks_mean: mean picks of successful episodes (None without a success).
        picks_boot95: scene-bootstrap 95 % interval of `picks_mean` (resamples without a
            success left out; None without a success).
        excess_picks_mean: mean of picks - oracle_picks over successful episodes whose scene
            has a known ORACLE pick count (None if there are none).
        compute_s_median: median computation time per episode [s].
        compute_s_iqr: (25 %, 75 %) quantiles of computation time per episode [s].
        compute_per_step_s_mean: mean computation time per step over all steps [s]
            (None if no episode made a step).
        drop_rate: share of episodes with at least one non-target drop.
        drop_ci95: Wilson 95 % interval of the drop rate.
        drop_boot95: scene-bootstrap 95 % interval of the drop rate.
        drops_mean: mean non-target drops per episode.
        drops_boot95: scene-bootstrap 95 % interval of `drops_mean`.
        disturbance_episodes: episodes whose record measured disturbances (not /1 lines);
            the disturbance statistics below are over these and None when there are none.
        disturbed_rate: share of those episodes with at least one disturbance.
        disturbed_ci95: Wilson 95 % interval of `disturbed_rate`.
        disturbed_boot95: scene-bootstrap 95 % interval of `disturbed_rate`.
        disturbances_mean: mean disturbances per episode.
        disturbances_boot95: scene-bootstrap 95 % interval of `disturbances_mean`.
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
    success_boot95: Interval
    picks_median: float | None
    picks_iqr: Interval | None
    picks_mean: float | None
    picks_boot95: Interval | None
    excess_picks_mean: float | None
    compute_s_median: float
    compute_s_iqr: Interval
    compute_per_step_s_mean: float | None
    drop_rate: float
    drop_ci95: Interval
    drop_boot95: Interval
    drops_mean: float
    drops_boot95: Interval
    disturbance_episodes: int
    disturbed_rate: float | None
    disturbed_ci95: Interval | None
    disturbed_boot95: Interval | None
    disturbances_mean: float | None
    disturbances_boot95: Interval | None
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


def _disturbances(
    episodes: list[EpisodeRecord], boot: SceneBootstrap, resamples: int, seed: int
) -> tuple[float | None, Interval | None, Interval | None, float | None, Interval | None]:
    """(rate, Wilson, bootstrap, mean, bootstrap of the mean) over the episodes that measured
    disturbances; `boot` holds the resamples of all `episodes`."""
    measured = [r for r in episodes if r.measured_disturbances]
    if not measured:
        return (None, None, None, None, None)
    if len(measured) < len(episodes):  # /1 lines among them: resample the measured ones
        boot = SceneBootstrap(measured, resamples, seed)
    disturbed = sum(r.disturbances > 0 for r in measured)
    return (
        disturbed / len(measured),
        wilson_ci95(disturbed, len(measured)),
        boot.mean_ci95(lambda r: r.disturbances > 0),
        float(np.mean([r.disturbances for r in measured])),
        boot.mean_ci95(lambda r: r.disturbances),
    )


def _summarize_one(
    policy: str, episodes: list[EpisodeRecord], resamples: int, seed: int
) -> PolicySummary:
    n = len(episodes)
    boot = SceneBootstrap(episodes, resamples, seed)
    successes = sum(r.success for r in episodes)
    won_picks = [r.picks for r in episodes if r.success]
    excess = [
        r.picks - r.oracle_picks for r in episodes if r.success and r.oracle_picks is not None
    ]
    compute_s = [r.compute_s for r in episodes]
    step_compute_s = [s.compute_s for r in episodes for s in r.steps]
    dropped = sum(r.drops > 0 for r in episodes)
    rate, wilson, boot95, mean, mean_boot95 = _disturbances(episodes, boot, resamples, seed)
    return PolicySummary(
        policy=policy,
        episodes=n,
        scenes=len({r.scene for r in episodes}),
        successes=successes,
        success_rate=successes / n,
        success_ci95=wilson_ci95(successes, n),
        success_boot95=boot.mean_ci95(lambda r: r.success),
        picks_median=float(np.median(won_picks)) if won_picks else None,
        picks_iqr=_quartiles(won_picks) if won_picks else None,
        picks_mean=float(np.mean(won_picks)) if won_picks else None,
        picks_boot95=boot.ratio_ci95(lambda r: r.picks * r.success, lambda r: r.success),
        excess_picks_mean=float(np.mean(excess)) if excess else None,
        compute_s_median=float(np.median(compute_s)),
        compute_s_iqr=_quartiles(compute_s),
        compute_per_step_s_mean=float(np.mean(step_compute_s)) if step_compute_s else None,
        drop_rate=dropped / n,
        drop_ci95=wilson_ci95(dropped, n),
        drop_boot95=boot.mean_ci95(lambda r: r.drops > 0),
        drops_mean=float(np.mean([r.drops for r in episodes])),
        drops_boot95=boot.mean_ci95(lambda r: r.drops),
        disturbance_episodes=sum(r.measured_disturbances for r in episodes),
        disturbed_rate=rate,
        disturbed_ci95=wilson,
        disturbed_boot95=boot95,
        disturbances_mean=mean,
        disturbances_boot95=mean_boot95,
        episode_s_mean=float(np.mean([r.episode_s for r in episodes])),
        reasons=dict(Counter(r.reason for r in episodes)),
        service_per_step_s=_per_step(episodes),
    )


def _per_step(episodes: list[EpisodeRecord]) -> dict[str, float]:
    steps = [s for r in episodes for s in r.steps]
    names = sorted({k for s in steps for k in s.service_s})
    return {k: float(np.mean([s.service_s.get(k, 0.0) for s in steps])) for k in names}


def summarize(
    records: Sequence[EpisodeRecord], resamples: int = RESAMPLES, seed: int = SEED
) -> list[PolicySummary]:
    """One summary per policy, in order of first appearance, ORACLE last.

    Args:
        records: the episodes of a run.
        resamples: scene-bootstrap draws per policy.
        seed: bootstrap seed; the same records and seed give the same intervals.

    Raises:
        ValueError: `records` is empty.
    """
    return [_summarize_one(p, eps, resamples, seed) for p, eps in by_policy(records).items()]


def label(policy: str) -> str:
    """A policy's name as tables print it: ORACLE reads as a reference bound."""
    return f"{policy} (reference bound)" if policy == ORACLE else policy


def policy_label(summary: PolicySummary) -> str:
    return label(summary.policy)


def _pct(rate: float | None) -> str:
    return MISSING if rate is None else f"{100 * rate:.1f}%"


def _ci(ci: Interval | None, scale: float = 100.0, spec: str = ".1f") -> str:
    return MISSING if ci is None else f"[{scale * ci[0]:{spec}}, {scale * ci[1]:{spec}}]"


def _mean_ci(mean: float | None, ci: Interval | None, spec: str) -> str:
    return MISSING if mean is None else f"{mean:{spec}} {_ci(ci, 1.0, spec)}"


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
            str(s.scenes),
            _pct(s.success_rate),
            _ci(s.success_boot95),
            _ci(s.success_ci95),
            _spread(s.picks_median, s.picks_iqr, "g"),
            _mean_ci(s.picks_mean, s.picks_boot95, ".2f"),
            _opt(s.excess_picks_mean, "+.1f"),
            _spread(s.compute_s_median, s.compute_s_iqr, ".3g"),
            _opt(s.compute_per_step_s_mean, ".3g"),
            f"{s.episode_s_mean:.1f}",
        ]
        for s in summaries
    ]


def harm_rows(summaries: Sequence[PolicySummary]) -> list[list[str]]:
    """The cells of the drops-and-disturbances table, one row per policy (`HARM_COLUMNS`)."""
    return [
        [
            policy_label(s),
            _pct(s.drop_rate),
            _ci(s.drop_boot95),
            _ci(s.drop_ci95),
            _mean_ci(s.drops_mean, s.drops_boot95, ".2f"),
            _pct(s.disturbed_rate),
            _ci(s.disturbed_boot95),
            _ci(s.disturbed_ci95),
            _mean_ci(s.disturbances_mean, s.disturbances_boot95, ".2f"),
        ]
        for s in summaries
    ]


def markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """One GitHub-markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def markdown_table(summaries: Sequence[PolicySummary]) -> str:
    """The summary (`COLUMNS`) and the drops-and-disturbances table (`HARM_COLUMNS`) as
    GitHub markdown, separated by a blank line."""
    return "\n\n".join(
        [markdown(COLUMNS, summary_rows(summaries)), markdown(HARM_COLUMNS, harm_rows(summaries))]
    )
