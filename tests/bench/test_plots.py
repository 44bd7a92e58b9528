"""The report's figures: what each draws (HUMAN line, ORACLE bound, load note), read from the
matplotlib objects rather than from pixels."""

from __future__ import annotations

import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from services.bench.plots import (
    HUMAN,
    HUMAN_LABEL,
    LOAD_NOTE,
    ORACLE_LABEL,
    compute_figure,
    drop_figure,
    excess_figure,
    excess_per_scene,
    picks_figure,
    success_figure,
)
from services.bench.records import EpisodeRecord, StepTimes
from services.bench.stats import ORACLE, summarize


def _record(
    policy: str, scene: str = "s1", trial: int = 0, success: bool = True, picks: int = 3,
    drops: int = 0, oracle_picks: int | None = 2, cell: str = "bench-0",
) -> EpisodeRecord:  # fmt: skip
    step = StepTimes(0, policy, 1, "picked", {"policy": 0.5, "motion": 0.5}, 2.0)
    return EpisodeRecord(
        scene=scene, policy=policy, trial=trial, seed=trial, success=success,
        reason="target_picked" if success else "no_graspable_object", detail="", picks=picks,
        drops=drops, oracle_picks=oracle_picks, episode_s=9.0, steps=(step,), cell=cell,
    )  # fmt: skip


def _run(with_human: bool) -> list[EpisodeRecord]:
    """random (half succeed), ORACLE (all succeed) and, if asked, HUMAN (3 of 4, one drop)."""
    out = []
    for scene in ("s1", "s2"):
        for trial in range(2):
            out.append(_record("random", scene, trial, success=trial == 0, picks=4 + trial))
            out.append(_record(ORACLE, scene, trial, picks=2))
            if with_human:
                won = (scene, trial) != ("s2", 1)
                out.append(_record(HUMAN, scene, trial, success=won, drops=int(not won)))
    return out


def _axes(fig: Figure) -> Axes:
    (ax,) = fig.axes
    return ax


def _bars(ax: Axes) -> dict[str, Rectangle]:
    return {p.get_gid(): p for p in ax.patches if isinstance(p, Rectangle) and p.get_gid()}


def _human_lines(ax: Axes) -> list[float]:
    return [float(line.get_ydata()[0]) for line in ax.lines if line.get_gid() == HUMAN]


def _legend_texts(ax: Axes) -> list[str]:
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend else []


def test_success_has_human_line_only_when_human_episodes_exist() -> None:
    """With HUMAN episodes: one labelled horizontal line at its rate and no HUMAN bar;
    without them: no line and no HUMAN legend entry."""
    ax = _axes(success_figure(summarize(_run(with_human=True), resamples=50)))
    assert _human_lines(ax) == [pytest.approx(75.0)]
    assert HUMAN not in _bars(ax)
    assert f"{HUMAN_LABEL}: 75%" in _legend_texts(ax)
    ax = _axes(success_figure(summarize(_run(with_human=False), resamples=50)))
    assert _human_lines(ax) == []
    assert not any(HUMAN_LABEL in t for t in _legend_texts(ax))


def test_success_draws_oracle_as_hatched_bound_apart() -> None:
    """ORACLE's 100 % is a hatched, unfilled bar at the right, past a divider, named in the
    legend and the tick as a privileged bound; a method's bar is filled."""
    ax = _axes(success_figure(summarize(_run(with_human=True), resamples=50)))
    bars = _bars(ax)
    assert list(bars) == ["random", ORACLE]
    oracle, method = bars[ORACLE], bars["random"]
    assert oracle.get_height() == pytest.approx(100.0) and oracle.get_hatch() == "//"
    assert oracle.get_facecolor()[:3] == (1.0, 1.0, 1.0) and method.get_hatch() is None
    assert method.get_height() == pytest.approx(50.0)
    assert ORACLE_LABEL in _legend_texts(ax)
    assert "privileged" in ax.get_xticklabels()[-1].get_text()
    dividers = [line.get_xdata()[0] for line in ax.lines if line.get_linestyle() == ":"]
    assert dividers == [pytest.approx(0.5)]  # between random (0) and ORACLE (1)
    assert ax.get_ylim()[1] > 100  # room above a 100 % bar for its value


def test_drop_rate_has_human_line_and_readable_scale() -> None:
    """HUMAN's drop rate (1 of 4) is a line at 25 %; the y axis ends near the highest
    interval instead of at 100 % so low rates stay readable."""
    summaries = summarize(_run(with_human=True), resamples=50)
    ax = _axes(drop_figure(summaries))
    assert _human_lines(ax) == [pytest.approx(25.0)]
    assert ax.get_ylim()[1] == pytest.approx(max(10.0, 25.0 * 1.45))
    assert {t.get_text() for t in ax.texts} >= {"0%"}


def test_compute_time_notes_machine_load_and_parallel_cells() -> None:
    """The x label says machine load inflates the times, and how many cells ran at once."""
    records = [*_run(with_human=False), _record("random", "s3", cell="bench-1")]
    ax = _axes(compute_figure(records))
    assert ax.get_xlabel().startswith(LOAD_NOTE) and "2 cells ran in parallel" in ax.get_xlabel()
    one_cell = _axes(compute_figure(_run(with_human=False)))
    assert one_cell.get_xlabel() == LOAD_NOTE
    assert [c.get_gid() for c in ax.patches] == ["random", ORACLE]


def test_picks_violins_count_successes_only() -> None:
    """One violin per policy with varied picks, ticks carrying n = successes (a failure's
    picks left out, a policy without a success left out); ORACLE's violin hatched."""
    records = [
        _record("random", "s1", 0, picks=3),
        _record("random", "s1", 1, picks=5),
        _record("random", "s1", 2, success=False, picks=10),
        _record("greedy", "s1", 0, success=False),
        _record(ORACLE, "s1", 0, picks=2),
        _record(ORACLE, "s1", 1, picks=3),
    ]
    ax = _axes(picks_figure(records))
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks == ["random\nn=2", "ORACLE\n(privileged\nbound)\nn=2"]
    bodies = {c.get_gid(): c for c in ax.collections if c.get_gid() in ("random", ORACLE)}
    assert set(bodies) == {"random", ORACLE}
    assert bodies[ORACLE].get_hatch() == "//" and bodies["random"].get_hatch() is None
    medians = [c for c in ax.collections if c.get_gid() == "median"]
    assert [float(c.get_segments()[0][0][1]) for c in medians] == [4.0, 2.5]


def test_excess_per_scene_is_mean_over_successes() -> None:
    """Per policy and scene: mean picks - ORACLE picks of the successes; ORACLE left out,
    scenes without an ORACLE count left out."""
    records = [
        _record("random", "s1", 0, picks=4),
        _record("random", "s1", 1, picks=6),
        _record("random", "s1", 2, success=False, picks=10),
        _record("random", "s2", 0, picks=5, oracle_picks=None),
        _record(ORACLE, "s1", 0, picks=2),
    ]
    assert excess_per_scene(records) == {"random": {"s1": pytest.approx(3.0)}}
    ax = _axes(excess_figure(records))
    assert [t.get_text() for t in ax.get_xticklabels()] == ["s1 (2)"]
    assert [line.get_ydata()[0] for line in ax.lines if line.get_gid() == ORACLE] == [0]
