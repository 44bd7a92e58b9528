"""The paper's figures of a benchmark run (Figs. 9-10), as PNG files.

Fig. 9 is success per method beside the distribution of picks, Fig. 10 computation time
beside the drop rate; a fifth plot gives the picks over ORACLE per scene. As in the paper,
the human experts (policy HUMAN) are a labelled horizontal line on the rate plots, not a bar.
ORACLE plans from privileged simulator state: it is drawn apart, as a hatched, unfilled
reference (bar or violin) right of a divider, never as one of the methods. Rate bars carry
the scene-bootstrap 95 % interval (`stats.py` says why that one).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure  # no pyplot: no backend, no global figure registry
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from services.bench.records import EpisodeRecord
from services.bench.stats import ORACLE, Interval, PolicySummary, by_policy

HUMAN = "human"  # the expert baseline's policy name (`torc bench --policies human`)
ORACLE_LABEL = "ORACLE (privileged bound)"
HUMAN_LABEL = "HUMAN (expert)"
LOAD_NOTE = "wall-clock time: machine load (parallel cells, other jobs) inflates it"
HEIGHT_IN = 4.0  # figure height [in] at 100 dpi; two figures stand side by side in the page
SLOT_IN = 0.85  # width per policy [in]: room for a name like "vlm_fixes_dg" unslanted
ORACLE_STYLE: dict[str, Any] = {"facecolor": "white", "edgecolor": "0.35", "hatch": "//"}
HUMAN_STYLE: dict[str, Any] = {"color": "k", "ls": "-.", "lw": 1.6}


def _figure(title: str, ylabel: str, width_in: float) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(width_in, HEIGHT_IN), dpi=100, layout="constrained")
    ax = fig.subplots()
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    return fig, ax


def _width(policies: int) -> float:
    """Figure width [in] for `policies` x positions."""
    return max(5.6, 1.2 + SLOT_IN * policies)


def _fill(policy: str, order: Sequence[str]) -> dict[str, Any]:
    """Face style of `policy`'s bar, violin or box: ORACLE hatched; else the colour of its
    place in `order` (all policies of the run), so one policy has one colour in every plot."""
    if policy == ORACLE:
        return ORACLE_STYLE
    return {"facecolor": f"C{list(order).index(policy)}", "edgecolor": "0.25"}


def _tick(policy: str) -> str:
    return "ORACLE\n(privileged\nbound)" if policy == ORACLE else policy


def _xticks(ax: Axes, policies: Sequence[str], extra: Sequence[str] = ()) -> None:
    """Policy names (each with its line of `extra`, if given) under their positions, and a
    divider before ORACLE."""
    names = [_tick(p) for p in policies]
    if extra:
        names = [f"{n}\n{e}" for n, e in zip(names, extra, strict=True)]
    ax.set_xticks(range(len(policies)), names)
    if ORACLE in policies:
        ax.axvline(policies.index(ORACLE) - 0.5, color="0.6", lw=0.8, ls=":")


def _legend(ax: Axes, policies: Sequence[str], human: float | None) -> None:
    """ORACLE's hatch and HUMAN's line (with its rate in [%]), those that are drawn."""
    handles: list[Patch | Line2D] = []
    if ORACLE in policies:
        handles.append(Patch(label=ORACLE_LABEL, **ORACLE_STYLE))
    if human is not None:
        handles.append(Line2D([], [], label=f"{HUMAN_LABEL}: {human:.0f}%", **HUMAN_STYLE))
    if handles:
        ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.9)


def _rate_bars(
    ax: Axes,
    bars: Sequence[tuple[str, float, Interval]],
    human: float | None,
    top: float,
    order: Sequence[str],
) -> None:
    """One bar per (policy, rate, ci95) in [%] with its 95 % interval and value; ORACLE
    hatched and apart; HUMAN's rate (if any) a labelled horizontal line; `top` the y limit."""
    for i, (policy, rate, (lo, hi)) in enumerate(bars):
        # A percentile interval need not hold the rate itself; a bar never gets a negative arm.
        err = [[100 * max(0.0, rate - lo)], [100 * max(0.0, hi - rate)]]
        ax.bar(i, 100 * rate, yerr=err, capsize=5, gid=policy, **_fill(policy, order))
        above = 100 * max(hi, rate) + 0.015 * top
        box = {"fc": "white", "ec": "none", "pad": 0.5}
        ax.text(i, above, f"{100 * rate:.0f}%", ha="center", va="bottom", fontsize=9, bbox=box)
    if human is not None:
        ax.axhline(100 * human, gid=HUMAN, **HUMAN_STYLE)
    policies = [p for p, _, _ in bars]
    _xticks(ax, policies)
    ax.set_xlim(-0.6, len(bars) - 0.4)
    ax.set_ylim(0, top)
    _legend(ax, policies, None if human is None else 100 * human)


def _split(
    summaries: Sequence[PolicySummary],
) -> tuple[list[PolicySummary], PolicySummary | None]:
    """The summaries drawn as bars (HUMAN left out) and HUMAN's summary, if any."""
    human = [s for s in summaries if s.policy == HUMAN]
    return [s for s in summaries if s.policy != HUMAN], (human[0] if human else None)


def success_figure(summaries: Sequence[PolicySummary]) -> Figure:
    """Success per policy with scene-bootstrap 95 % intervals (Fig. 9 left); HUMAN a line,
    ORACLE a hatched bar apart."""
    bars, human = _split(summaries)
    fig, ax = _figure("Target retrieval success", "success rate [%]", _width(len(bars)))
    top = 125.0  # room above a 100 % bar for its value and the legend
    _rate_bars(
        ax,
        [(s.policy, s.success_rate, s.success_boot95) for s in bars],
        None if human is None else human.success_rate,
        top,
        [s.policy for s in summaries],
    )
    ax.set_yticks(range(0, 101, 20))
    return fig


def drop_figure(summaries: Sequence[PolicySummary]) -> Figure:
    """Share of episodes with a non-target drop per policy, scene-bootstrap 95 % intervals
    (Fig. 10 right); HUMAN a line, ORACLE a hatched bar apart."""
    bars, human = _split(summaries)
    fig, ax = _figure(
        "Episodes with a non-target object dropped", "drop rate [%]", _width(len(bars))
    )
    highest = max([s.drop_boot95[1] for s in bars] + [s.drop_rate for s in summaries])
    _rate_bars(
        ax,
        [(s.policy, s.drop_rate, s.drop_boot95) for s in bars],
        None if human is None else human.drop_rate,
        max(10.0, 100 * highest * 1.45),  # a low rate keeps a readable scale
        [s.policy for s in summaries],
    )
    return fig


def _violins(ax: Axes, data: dict[str, list[float]], order: Sequence[str]) -> None:
    """A violin, its median and every value (jittered) per policy; ORACLE hatched; `order`
    all policies of the run (see `_fill`)."""
    policies = list(data)
    jitter = np.random.default_rng(0)  # fixed: the same records give the same picture
    for i, (policy, values) in enumerate(data.items()):
        if len(set(values)) > 1:
            parts = ax.violinplot([values], [i], showextrema=False, widths=0.8)
            for body in cast(list[PolyCollection], parts["bodies"]):  # one violin: one body
                body.set(alpha=0.55, gid=policy, **_fill(policy, order))
        xs = i + jitter.uniform(-0.12, 0.12, len(values))
        ax.scatter(xs, values, s=6, color="0.2", alpha=0.4, zorder=3, lw=0)
        ax.hlines(np.median(values), i - 0.3, i + 0.3, color="k", lw=2, zorder=4, gid="median")
    _xticks(ax, policies, [f"n={len(v)}" for v in data.values()])
    ax.set_xlim(-0.6, len(policies) - 0.4)


def picks_figure(records: Sequence[EpisodeRecord]) -> Figure:
    """Distribution of picks of the successful episodes per policy (Fig. 9 right): violin,
    median bar and every episode as a dot."""
    groups = by_policy(records)
    won = {p: [float(r.picks) for r in eps if r.success] for p, eps in groups.items()}
    won = {p: v for p, v in won.items() if v}  # a policy without a success has no violin
    fig, ax = _figure("Picks per successful episode", "picks [count]", _width(len(won)))
    if won:
        _violins(ax, won, list(groups))
    else:
        ax.text(0.5, 0.5, "no successful episodes", ha="center", transform=ax.transAxes)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    return fig


def compute_figure(records: Sequence[EpisodeRecord]) -> Figure:
    """Computation time per episode per policy (Fig. 10 left), box plot with a note that
    machine load affects it; log axis past two decades."""
    data = {p: [r.compute_s for r in eps] for p, eps in by_policy(records).items()}
    fig, ax = _figure("Computation time per episode", "computation time [s]", _width(len(data)))
    boxes = ax.boxplot(
        list(data.values()),
        positions=range(len(data)),
        patch_artist=True,
        medianprops={"color": "k"},
    )
    for policy, box in zip(data, boxes["boxes"], strict=True):
        box.set(gid=policy, **_fill(policy, list(data)))
    _xticks(ax, list(data))
    positive = [v for vs in data.values() for v in vs if v > 0]
    if positive and max(positive) / min(positive) > 100:
        ax.set_yscale("log")
    cells = len({r.cell for r in records if r.cell})
    note = LOAD_NOTE + (f"; {cells} cells ran in parallel" if cells > 1 else "")
    ax.set_xlabel(note, fontsize=8, style="italic")
    return fig


def excess_per_scene(records: Sequence[EpisodeRecord]) -> dict[str, dict[str, float]]:
    """Policy -> scene -> mean picks over ORACLE's of its successful episodes, for scenes
    with a known ORACLE pick count; ORACLE itself left out."""
    out: dict[str, dict[str, float]] = {}
    for policy, eps in by_policy(records).items():
        if policy == ORACLE:
            continue
        excess: dict[str, list[int]] = {}
        for r in eps:
            if r.success and r.oracle_picks is not None:
                excess.setdefault(r.scene, []).append(r.picks - r.oracle_picks)
        if excess:
            out[policy] = {s: float(np.mean(v)) for s, v in excess.items()}
    return out


def excess_figure(records: Sequence[EpisodeRecord]) -> Figure:
    """Mean picks over ORACLE's per scene and policy (successful episodes), scenes ordered by
    ORACLE's pick count; 0 is ORACLE's own count."""
    fig, ax = _figure("Picks over ORACLE per scene", "picks − ORACLE picks [count]", 11.4)
    excess = excess_per_scene(records)
    order = list(by_policy(records))
    oracle = {r.scene: r.oracle_picks for r in records if r.oracle_picks is not None}
    scenes = sorted({s for per in excess.values() for s in per}, key=lambda s: (oracle[s], s))
    ax.axhline(0, gid=ORACLE, color="0.35", ls="--", label="ORACLE")
    if not scenes:
        ax.text(0.5, 0.5, "no successful episode on a scene with an ORACLE pick count",
                ha="center", transform=ax.transAxes)  # fmt: skip
        return fig
    where = {s: i for i, s in enumerate(scenes)}
    width = 0.7 / len(excess)
    for k, (policy, per) in enumerate(excess.items()):
        xs = [where[s] + (k - (len(excess) - 1) / 2) * width for s in per]
        colour = _fill(policy, order)["facecolor"]
        ax.scatter(xs, list(per.values()), s=18, label=policy, color=colour, zorder=3, gid=policy)
    ticks = [f"{s} ({oracle[s]})" for s in scenes]
    ax.set_xticks(range(len(scenes)), ticks, rotation=90, fontsize=7)
    ax.set_xlabel("scene (ORACLE picks)")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(loc="upper left", fontsize=8, ncols=len(excess))
    return fig


def plot_success_rate(summaries: Sequence[PolicySummary], out_dir: Path) -> Path:
    """`success_figure` saved as success_rate.png in `out_dir`."""
    return _save(success_figure(summaries), out_dir / "success_rate.png")


def plot_drop_rate(summaries: Sequence[PolicySummary], out_dir: Path) -> Path:
    """`drop_figure` saved as drop_rate.png in `out_dir`."""
    return _save(drop_figure(summaries), out_dir / "drop_rate.png")


def plot_picks(records: Sequence[EpisodeRecord], out_dir: Path) -> Path:
    """`picks_figure` saved as picks.png in `out_dir`."""
    return _save(picks_figure(records), out_dir / "picks.png")


def plot_compute_time(records: Sequence[EpisodeRecord], out_dir: Path) -> Path:
    """`compute_figure` saved as compute_time.png in `out_dir`."""
    return _save(compute_figure(records), out_dir / "compute_time.png")


def plot_picks_over_oracle(records: Sequence[EpisodeRecord], out_dir: Path) -> Path:
    """`excess_figure` saved as picks_over_oracle.png in `out_dir`."""
    return _save(excess_figure(records), out_dir / "picks_over_oracle.png")


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)  # a bare Figure is freed with its last reference: nothing to close
    return path
