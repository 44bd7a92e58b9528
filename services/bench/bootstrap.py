"""Scene-level (two-stage) bootstrap of per-episode benchmark quantities.

Episodes are not independent: a run is ~40 scenes x 10 trials, and trials of one scene share
its layout, so they tend to succeed or fail together. Treating all 400 episodes as
independent (the Wilson interval) then overstates the evidence. The two-stage bootstrap
resamples what was sampled: scenes with replacement, then the trials of each chosen scene
with replacement (Davison & Hinkley 1997, "Bootstrap Methods and their Application",
sec. 3.8). It counts the within-scene spread twice and so errs slightly wide, the side a
reviewer can trust; with few scenes (under ~10) any bootstrap interval runs narrow.

`resample_counts` gives how often each episode enters each resample; multiplied with
per-episode values it gives resampled sums, and a statistic is a ratio of two such sums
(successes / episodes, picks of successes / successes). `SceneBootstrap` holds one set of
counts for a set of episodes, so every statistic of a policy sees the same resamples, and a
paired comparison can give both policies' episodes on one (scene, trial) the same weight.
"""

from __future__ import annotations

import functools
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from services.bench.records import EpisodeRecord

RESAMPLES = 2000  # bootstrap draws; >= 1000 is the usual advice for percentile intervals
SEED = 0  # fixed, so a report is reproducible to the digit
Interval = tuple[float, float]


def resample_counts(
    trials_per_scene: Sequence[int], resamples: int = RESAMPLES, seed: int = SEED
) -> np.ndarray:
    """How often each episode appears in each two-stage bootstrap resample.

    Each resample picks len(trials_per_scene) scenes with replacement, then, for every picked
    scene, as many trials as it has, with replacement from its own trials. Episodes are
    numbered scene by scene: scene 0's trials first, then scene 1's, and so on.

    Args:
        trials_per_scene: the number of episodes of each scene, each >= 1.
        resamples: bootstrap draws B.
        seed: seed of the numpy Generator; the same seed and counts give the same draws.

    Returns:
        Read-only float array of shape (B, sum(trials_per_scene)) holding whole counts;
        `counts @ values` gives each resample's sums of per-episode values, and each row
        sums to the episodes resampled.

    Raises:
        ValueError: no scene, a scene without trials, or B < 1.
    """
    sizes = tuple(int(n) for n in trials_per_scene)
    if not sizes or min(sizes) < 1 or resamples < 1:
        raise ValueError(
            f"need >= 1 scene, >= 1 trial per scene and >= 1 resample, got trials per scene "
            f"{list(sizes)} and {resamples} resamples"
        )
    return _counts(sizes, resamples, seed)


@functools.lru_cache(maxsize=8)  # a run's policies mostly share one layout: draw it once
def _counts(sizes: tuple[int, ...], resamples: int, seed: int) -> np.ndarray:
    counts = np.array(sizes, dtype=np.intp)
    n_scenes, max_trials, episodes = counts.size, int(counts.max()), int(counts.sum())
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])  # index of each scene's trial 0
    rng = np.random.default_rng(seed)
    picked = rng.integers(0, n_scenes, size=(resamples, n_scenes))  # stage 1: scenes
    here = counts[picked][..., None]  # (B, S, 1) trials of each picked scene
    trial = rng.integers(0, here, size=(resamples, n_scenes, max_trials))  # stage 2: trials
    slot = first[picked][..., None] + trial
    slot = np.where(np.arange(max_trials) < here, slot, episodes)  # unused slots -> a spare bin
    slot += (episodes + 1) * np.arange(resamples)[:, None, None]  # one run of bins per draw
    tally = np.bincount(slot.ravel(), minlength=resamples * (episodes + 1))
    out = tally.reshape(resamples, episodes + 1)[:, :episodes].astype(float)
    out.flags.writeable = False  # shared by every caller with the same layout
    return out


def percentile_ci95(draws: np.ndarray) -> Interval | None:
    """2.5 % and 97.5 % quantiles of the finite draws; None if none is finite.

    A ratio statistic is NaN in a draw whose denominator is 0 (picks of successes in a
    resample without a success); those draws are left out.
    """
    finite = draws[np.isfinite(draws)]
    if finite.size == 0:
        return None
    lo, hi = np.quantile(finite, [0.025, 0.975])
    return (float(lo), float(hi))


class SceneBootstrap:
    """Two-stage resamples of one set of episodes, and percentile intervals over them.

    Args:
        episodes: the episodes, any order; they are kept sorted by (scene, trial).
        resamples: bootstrap draws B.
        seed: seed of the numpy Generator; the same episodes and seed give the same intervals.

    Raises:
        ValueError: `episodes` is empty.
    """

    def __init__(
        self, episodes: Sequence[EpisodeRecord], resamples: int = RESAMPLES, seed: int = SEED
    ) -> None:
        self.episodes = sorted(episodes, key=lambda r: (r.scene, r.trial))
        trials = Counter(r.scene for r in self.episodes)  # insertion order = scene order
        self.counts = resample_counts(list(trials.values()), resamples, seed)

    def _sums(self, value: Callable[[EpisodeRecord], float]) -> np.ndarray:
        return self.counts @ np.array([float(value(r)) for r in self.episodes])

    def mean_ci95(self, value: Callable[[EpisodeRecord], float]) -> Interval:
        """95 % interval of the mean of `value` per episode (a bool gives a rate)."""
        interval = percentile_ci95(self._sums(value) / self.counts.sum(axis=1))
        if interval is None:  # unreachable: every resample holds episodes
            raise ValueError("no resample holds an episode")
        return interval

    def ratio_ci95(
        self,
        numerator: Callable[[EpisodeRecord], float],
        denominator: Callable[[EpisodeRecord], float],
    ) -> Interval | None:
        """95 % interval of sum(numerator) / sum(denominator) over the episodes (picks of
        successes: numerator picks * success, denominator success); resamples whose
        denominator is 0 are left out, None if all are."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return percentile_ci95(self._sums(numerator) / self._sums(denominator))
