"""Paired comparison of two policies on the episodes both ran: bootstrap and McNemar.

Episode seeds derive from the run seed, the scene and the trial, never the policy, so trial
t of scene s starts both policies from the same simulator state (`initial_state` says so
when recorded). Pairs are therefore (scene, trial) episodes both policies ran.

- The success-rate difference gets a paired scene bootstrap: the same resampled scenes and
  trials for both policies (`bootstrap.SceneBootstrap` over the pairs).
- McNemar's exact test runs on scenes, not trials: a scene counts as a success for a policy
  when more than half of its paired trials succeed (a tie is not a success). Per-trial
  pairs would give 10x the count, but trials of one scene are not independent, and the
  test assumes independent pairs; scenes are.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from services.bench.bootstrap import RESAMPLES, SEED, Interval, SceneBootstrap
from services.bench.records import EpisodeRecord
from services.bench.stats import by_policy, label

COMPARISON_COLUMNS = (
    "policy vs baseline",
    "scenes",
    "pairs",
    "success difference",
    "95% CI scene bootstrap (paired)",
    "scenes won only by policy / only by baseline",
    "McNemar exact p (per-scene majority)",
    "pairs with different initial state",
)
COMPARISON_NOTE = (
    "Each policy against each one listed before it, on the (scene, trial) episodes both ran "
    "(same seed, so the same initial scene). The difference is policy minus baseline success "
    "rate; its interval resamples the shared scenes, and their trials, once for both policies. "
    "McNemar's exact test counts a scene as a success when more than half its trials succeed, "
    "so that its pairs are independent scenes, not correlated trials; reducing a scene to "
    "its majority discards the split of its trials, so McNemar is the more conservative of "
    "the two. Overlapping per-policy "
    "intervals do not show two policies equal: this paired difference is the comparison to "
    "quote."
)


@dataclass(frozen=True)
class PairedComparison:
    """`policy` against `baseline` on the (scene, trial) episodes both ran.

    Attributes:
        policy: the policy compared.
        baseline: the policy it is compared against.
        scenes: scenes with at least one pair.
        pairs: (scene, trial) episodes both policies ran.
        success_diff: policy minus baseline success rate over the pairs, in [-1, 1].
        diff_boot95: paired scene-bootstrap 95 % interval of `success_diff`.
        policy_only: scenes that only `policy` won (majority of its paired trials).
        baseline_only: scenes that only `baseline` won.
        mcnemar_p: two-sided exact McNemar p-value over `policy_only` and `baseline_only`.
        state_mismatches: pairs whose recorded initial-state hashes differ (0 when the
            pairing holds or the hashes were not recorded).
    """

    policy: str
    baseline: str
    scenes: int
    pairs: int
    success_diff: float
    diff_boot95: Interval
    policy_only: int
    baseline_only: int
    mcnemar_p: float
    state_mismatches: int


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value for b and c discordant pairs.

    Under no difference each discordant pair goes either way with probability 1/2, so the
    p-value is twice the binomial(b + c, 1/2) tail at min(b, c), capped at 1
    (9 against 3 -> 2 * (1 + 12 + 66 + 220) / 2**12 = 0.146).

    Raises:
        ValueError: a negative count.
    """
    if b < 0 or c < 0:
        raise ValueError(f"need non-negative discordant counts, got {b} and {c}")
    n = b + c
    tail = sum(math.comb(n, k) for k in range(min(b, c) + 1))
    return min(1.0, 2 * tail / 2**n)


def _majority(episodes: Sequence[EpisodeRecord]) -> dict[str, bool]:
    """Per scene: more than half of its episodes succeeded."""
    won = Counter(r.scene for r in episodes if r.success)
    ran = Counter(r.scene for r in episodes)
    return {scene: 2 * won[scene] > n for scene, n in ran.items()}


def compare(
    policy: Sequence[EpisodeRecord],
    baseline: Sequence[EpisodeRecord],
    resamples: int = RESAMPLES,
    seed: int = SEED,
) -> PairedComparison:
    """Compare the episodes of one policy with those of a baseline on their shared pairs.

    Args:
        policy: episodes of the policy compared (one policy).
        baseline: episodes of the baseline (another policy).
        resamples: scene-bootstrap draws.
        seed: bootstrap seed; the same episodes and seed give the same interval.

    Raises:
        ValueError: the two share no (scene, trial).
    """
    theirs = {(r.scene, r.trial): r for r in baseline}
    ours = [r for r in policy if (r.scene, r.trial) in theirs]
    name = policy[0].policy if policy else "?"
    other = baseline[0].policy if baseline else "?"
    if not ours:
        raise ValueError(f"{name} and {other} share no (scene, trial) episode to compare on")

    def pair(r: EpisodeRecord) -> EpisodeRecord:
        return theirs[r.scene, r.trial]

    boot = SceneBootstrap(ours, resamples, seed)
    won, won_base = _majority(ours), _majority([pair(r) for r in ours])
    policy_only = sum(won[s] and not won_base[s] for s in won)
    baseline_only = sum(won_base[s] and not won[s] for s in won)
    return PairedComparison(
        policy=name,
        baseline=other,
        scenes=len(won),
        pairs=len(ours),
        success_diff=sum(r.success - pair(r).success for r in ours) / len(ours),
        diff_boot95=boot.mean_ci95(lambda r: r.success - pair(r).success),
        policy_only=policy_only,
        baseline_only=baseline_only,
        mcnemar_p=mcnemar_exact(policy_only, baseline_only),
        state_mismatches=sum(
            bool(r.initial_state and pair(r).initial_state)
            and r.initial_state != pair(r).initial_state
            for r in ours
        ),
    )


def compare_all(
    records: Sequence[EpisodeRecord], resamples: int = RESAMPLES, seed: int = SEED
) -> list[PairedComparison]:
    """Each policy against each one before it (order of `stats.by_policy`, ORACLE last), on
    the pairs they share; policies with no shared pair are left out."""
    groups = list(by_policy(records).items())
    return [
        compare(episodes, base_episodes, resamples, seed)
        for i, (_, episodes) in enumerate(groups)
        for _, base_episodes in groups[:i]
        if {(r.scene, r.trial) for r in episodes} & {(r.scene, r.trial) for r in base_episodes}
    ]


def comparison_rows(comparisons: Sequence[PairedComparison]) -> list[list[str]]:
    """The cells of the comparison table, one row per pair, in `COMPARISON_COLUMNS` order."""
    return [
        [
            f"{label(c.policy)} vs {label(c.baseline)}",
            str(c.scenes),
            str(c.pairs),
            f"{100 * c.success_diff:+.1f} pp",
            f"[{100 * c.diff_boot95[0]:+.1f}, {100 * c.diff_boot95[1]:+.1f}]",
            f"{c.policy_only} / {c.baseline_only}",
            f"{c.mcnemar_p:.3g}",
            str(c.state_mismatches),
        ]
        for c in comparisons
    ]
