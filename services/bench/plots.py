"""The paper's four figures of a benchmark run, as PNG files.

ORACLE plans from privileged simulator state, so it is drawn as a reference line or grey,
never as one of the methods. Rate bars carry the scene-bootstrap 95 % interval
(`stats.py` says why that one).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.figure import Figure  # no pyplot: no backend, no global figure registry
from matplotlib.ticker import MaxNLocator

from services.bench.records import EpisodeRecord
from services.bench.stats import ORACLE, Interval, PolicySummary, by_policy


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
        # A percentile interval need not hold the rate itself; a bar never gets a negative arm.
        err = [[100 * max(0.0, rate - lo)], [100 * max(0.0, hi - rate)]]
        ax.bar(i, 100 * rate, yerr=err, capsize=5, color=color)
        ax.text(i, 100 * hi + 1.5, f"{100 * rate:.0f}%", ha="center", va="bottom")
    ax.set_xticks(range(len(bars)), [_tick(p) for p, _, _ in bars])
    ax.set_ylim(0, 110)


def plot_success_rate(summaries: Sequence[PolicySummary], out_dir: Path) -> Path:
    """Success-rate bars with scene-bootstrap 95 % intervals, ORACLE as a dashed line."""
    fig, ax = _figure("Target retrieval success", "success rate [%]")
    _rate_bars(
        ax, [(s.policy, s.success_rate, s.success_boot95) for s in summaries if not s.is_oracle]
    )
    oracle = [s for s in summaries if s.is_oracle]
    if oracle:
        rate = 100 * oracle[0].success_rate
        ax.axhline(rate, ls="--", color="k", label="ORACLE (reference bound)")
        ax.legend(loc="best")
    return _save(fig, out_dir / "success_rate.png")


def plot_drop_rate(summaries: Sequence[PolicySummary], out_dir: Path) -> Path:
    """Share of episodes with a non-target drop per policy, scene-bootstrap 95 % intervals."""
    fig, ax = _figure("Episodes with a non-target object dropped", "drop rate [%]")
    _rate_bars(ax, [(s.policy, s.drop_rate, s.drop_boot95) for s in summaries])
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
