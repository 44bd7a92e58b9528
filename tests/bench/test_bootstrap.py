"""The two-stage scene bootstrap: resample counts, percentile intervals, SceneBootstrap."""

from __future__ import annotations

import numpy as np
import pytest

from services.bench.bootstrap import SceneBootstrap, percentile_ci95, resample_counts
from services.bench.records import EpisodeRecord


def episode(scene: str, trial: int, success: bool, picks: int = 3) -> EpisodeRecord:
    return EpisodeRecord(
        scene=scene, policy="random", trial=trial, seed=trial, success=success,
        reason="target_picked" if success else "budget", detail="", picks=picks, drops=0,
        oracle_picks=None, episode_s=1.0, steps=(),
    )  # fmt: skip


def test_each_resample_takes_whole_scenes_of_their_own_trials() -> None:
    """Per resample, a scene's episodes are drawn (times the scene was picked) x its trial
    count, and the scenes picked add up to the scene count."""
    sizes = [3, 5, 1]
    counts = resample_counts(sizes, resamples=500, seed=1)
    assert counts.shape == (500, 9)
    per_scene = np.stack([counts[:, :3].sum(1), counts[:, 3:8].sum(1), counts[:, 8]], axis=1)
    picked = per_scene / np.array(sizes)
    assert np.array_equal(picked, np.round(picked))  # whole scenes only
    assert np.all(picked.sum(axis=1) == len(sizes))
    assert counts[:, :3].max() > 1  # trials are drawn with replacement inside a scene


def test_counts_are_determined_by_the_seed() -> None:
    """The same seed gives the same counts; another seed other counts."""
    a, b = resample_counts([10] * 40, seed=0), resample_counts([10] * 40, seed=0)
    assert a.shape == (2000, 400) and np.array_equal(a, b)
    assert not np.array_equal(a, resample_counts([10] * 40, seed=1))


@pytest.mark.parametrize(("sizes", "resamples"), [([], 10), ([3, 0], 10), ([3], 0)])
def test_counts_refuse_empty_input(sizes: list[int], resamples: int) -> None:
    """No scene, a scene without trials, or no resample raise ValueError."""
    with pytest.raises(ValueError, match="need >= 1 scene"):
        resample_counts(sizes, resamples)


def test_percentile_interval_leaves_out_undefined_draws() -> None:
    """NaN draws (a ratio over an empty resample) are skipped; all NaN gives None."""
    draws = np.concatenate([np.linspace(0.0, 1.0, 1001), [np.nan] * 50])
    assert percentile_ci95(draws) == pytest.approx((0.025, 0.975))
    assert percentile_ci95(np.array([np.nan, np.nan])) is None


def test_all_success_collapses_to_one() -> None:
    """Every episode a success: every resample's rate is 1, the interval is exactly [1, 1]."""
    boot = SceneBootstrap([episode(f"s{s}", t, True) for s in range(5) for t in range(4)])
    assert boot.mean_ci95(lambda r: r.success) == (1.0, 1.0)


def test_interval_ignores_record_order() -> None:
    """Shuffled records give the same interval: episodes are ordered by (scene, trial)."""
    eps = [episode(f"s{s}", t, (s * t) % 3 == 0) for s in range(8) for t in range(5)]
    shuffled = [eps[i] for i in np.random.default_rng(3).permutation(len(eps))]
    rate = SceneBootstrap(eps).mean_ci95(lambda r: r.success)
    assert rate == SceneBootstrap(shuffled).mean_ci95(lambda r: r.success)


def test_ratio_over_successes_only() -> None:
    """Picks of successes: failed episodes' picks never enter; no success at all gives None."""
    eps = [episode(f"s{s}", 0, True, picks=4) for s in range(3)]
    eps += [episode(f"f{s}", 0, False, picks=99) for s in range(3)]
    boot = SceneBootstrap(eps)
    assert boot.ratio_ci95(lambda r: r.picks * r.success, lambda r: r.success) == (4.0, 4.0)
    fails = SceneBootstrap([episode("f", 0, False)])
    assert fails.ratio_ci95(lambda r: r.picks * r.success, lambda r: r.success) is None
