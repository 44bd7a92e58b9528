"""The benchmark report: per-policy statistics, tables, plots, the HTML page and the CLI."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from services.bench.plots import plot_picks
from services.bench.records import EpisodeRecord, StepTimes, append_record
from services.bench.report import main, write_report
from services.bench.stats import (
    COLUMNS,
    HARM_COLUMNS,
    markdown_table,
    summarize,
    summary_rows,
    wilson_ci95,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PLOT_NAMES = (
    "success_rate.png",
    "picks.png",
    "compute_time.png",
    "drop_rate.png",
    "picks_over_oracle.png",
)
V1_LINES = Path(__file__).parent / "data" / "episodes_v1.jsonl"  # two lines of a real /1 run


def _record(
    policy: str,
    scene: str = "s1",
    trial: int = 0,
    success: bool = True,
    picks: int = 2,
    drops: int = 0,
    oracle_picks: int | None = 2,
    policy_s: tuple[float, ...] = (0.5,),
    reason: str = "",
) -> EpisodeRecord:
    """An episode with one step per entry of `policy_s`; each step also spends 10 s in sim."""
    steps = tuple(
        StepTimes(k, policy, k + 1, "picked", {"sim": 10.0, "policy": s, "motion": 0.5}, 11.0)
        for k, s in enumerate(policy_s)
    )
    return EpisodeRecord(
        scene=scene,
        policy=policy,
        trial=trial,
        seed=trial,
        success=success,
        reason=reason or ("target_picked" if success else "no_graspable_object"),
        detail="",
        picks=picks,
        drops=drops,
        oracle_picks=oracle_picks,
        episode_s=20.0,
        steps=steps,
        versions={"torc": "0.1.0"},
    )


def _run() -> list[EpisodeRecord]:
    """Two policies and ORACLE (listed first) on two scenes, two trials each."""
    out = []
    for policy in ("oracle", "greedy", "random"):
        for scene in ("s1", "s2"):
            for trial in range(2):
                won = policy != "random" or trial == 0
                out.append(_record(policy, scene, trial, success=won, picks=2 + trial))
    return out


def test_wilson_interval_matches_known_values() -> None:
    """8 of 10 gives about (0.490, 0.943); the bounds stay inside [0, 1] at 0 and n."""
    lo, hi = wilson_ci95(8, 10)
    assert lo == pytest.approx(0.4902, abs=5e-4)
    assert hi == pytest.approx(0.9433, abs=5e-4)
    assert wilson_ci95(0, 10)[0] == 0.0
    assert wilson_ci95(10, 10)[1] == 1.0
    assert wilson_ci95(0, 10)[1] == pytest.approx(0.2775, abs=5e-4)


def test_wilson_interval_rejects_impossible_counts() -> None:
    """No episodes, or more successes than episodes, raise ValueError."""
    with pytest.raises(ValueError):
        wilson_ci95(0, 0)
    with pytest.raises(ValueError):
        wilson_ci95(3, 2)


def test_summary_statistics_of_one_policy() -> None:
    """Rate, picks quartiles and excess picks use successes only; compute excludes sim."""
    records = [
        _record("greedy", "a", picks=2, oracle_picks=2, drops=0, policy_s=(1.0,)),
        _record("greedy", "b", picks=3, oracle_picks=2, drops=2, policy_s=(1.0, 1.0)),
        _record("greedy", "c", picks=4, oracle_picks=None, drops=1, policy_s=(3.0,)),
        _record("greedy", "d", picks=5, oracle_picks=1, drops=0, policy_s=(0.0, 0.0, 1.0)),
        _record("greedy", "e", success=False, picks=9, oracle_picks=1, policy_s=()),
    ]
    (s,) = summarize(records)
    assert (s.policy, s.episodes, s.scenes, s.successes) == ("greedy", 5, 5, 4)
    assert s.success_rate == pytest.approx(0.8)
    assert s.success_ci95 == wilson_ci95(4, 5)
    assert s.picks_median == pytest.approx(3.5)  # the failure's 9 picks are left out
    assert s.picks_iqr == pytest.approx((2.75, 4.25))
    assert s.excess_picks_mean == pytest.approx((0 + 1 + 4) / 3)  # scene c has no ORACLE
    # Episode compute = policy + motion per step: 1.5, 3.0, 3.5, 2.5, 0.0.
    assert s.compute_s_median == pytest.approx(2.5)
    assert s.compute_s_iqr == pytest.approx((1.5, 3.0))
    assert s.compute_per_step_s_mean == pytest.approx(10.5 / 7)
    assert s.drop_rate == pytest.approx(0.4)
    assert s.drop_ci95 == wilson_ci95(2, 5)
    assert s.drops_mean == pytest.approx(0.6)
    assert s.episode_s_mean == pytest.approx(20.0)
    assert s.reasons == {"target_picked": 4, "no_graspable_object": 1}
    assert s.service_per_step_s == pytest.approx({"motion": 0.5, "policy": 1.0, "sim": 10.0})


def test_policy_without_success_has_no_pick_statistics() -> None:
    """No success: picks and excess picks are None and print as a dash."""
    (s,) = summarize([_record("random", success=False), _record("random", success=False)])
    assert s.success_rate == 0.0
    assert (s.picks_median, s.picks_iqr, s.excess_picks_mean) == (None, None, None)
    assert (s.picks_mean, s.picks_boot95) == (None, None)
    row = summary_rows([s])[0]
    assert row[6] == row[7] == row[8] == "–"


def test_policies_keep_first_appearance_order_with_oracle_last() -> None:
    """ORACLE is summarized last whatever its position in the records."""
    assert [s.policy for s in summarize(_run())] == ["greedy", "random", "oracle"]


def test_markdown_table_rows_and_oracle_label() -> None:
    """Per table one header, one rule and one row per policy; ORACLE's row reads as reference
    bound; success shows the scene-bootstrap interval, then Wilson's."""
    summary, harm = (t.splitlines() for t in markdown_table(summarize(_run())).split("\n\n"))
    assert len(summary) == len(harm) == 2 + 3
    assert all(line.count("|") == len(COLUMNS) + 1 for line in summary)
    assert all(line.count("|") == len(HARM_COLUMNS) + 1 for line in harm)
    assert summary[-1].startswith(
        "| oracle (reference bound) | 4 | 2 | 100.0% | [100.0, 100.0] | [51.0, 100.0] |"
    )
    assert summary[3].startswith("| random | 4 | 2 | 50.0% | [")
    assert "| [15.0, 85.0] | 2 [2, 2] | 2.00 [2.00, 2.00] | +0.0 |" in summary[3]
    assert harm[3] == "| random | 0.0% | [0.0, 0.0] | [0.0, 49.0] | 0.00 [0.00, 0.00] " + (
        "| 0.0% | [0.0, 0.0] | [0.0, 49.0] | 0.00 [0.00, 0.00] |"
    )


def test_write_report_writes_page_and_plots(tmp_path: Path) -> None:
    """report.html and five PNGs land in out_dir; the page names every policy and scene and
    sets the figures side by side in the paper's pairs (Fig. 9: success and picks, Fig. 10:
    computation time and drops)."""
    records = [*_run(), _record("greedy", "<b>", trial=0)]
    out_dir = tmp_path / "report"
    page = write_report(records, out_dir, title="run <1>", notes=["seed & co"])
    assert page == out_dir / "report.html"
    for name in PLOT_NAMES:
        data = (out_dir / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 1000
    text = page.read_text()
    for name in (*PLOT_NAMES, "greedy", "random", "s1", "s2", "target_picked", "torc=0.1.0"):
        assert name in text
    assert "oracle (reference bound)" in text and "privileged simulator state" in text
    assert "&lt;b&gt;" in text and "<b>" not in text
    assert "run &lt;1&gt;" in text and "seed &amp; co" in text
    assert "Time per step and service" in text and "<th>sim</th>" in text
    assert text.index("<td>random</td>") < text.index("<td>oracle (reference bound)</td>")
    assert "95% CI Wilson, episodes as independent" in text and "scene bootstrap" in text
    assert "it is the interval to quote" in text
    assert "<th>disturbances/episode [95% CI scene bootstrap]</th>" in text
    assert "<h2>Paired comparisons</h2>" in text and "McNemar" in text
    assert "<td>random vs greedy</td>" in text
    assert '<tr class="reference"><td>oracle (reference bound) vs greedy</td>' in text
    rows = text.split("<h3>")[1:]
    assert [r.split("</h3>")[0] for r in rows] == [
        "Fig. 9: success and picks",
        "Fig. 10: computation time and drops",
        "Picks over ORACLE per scene",
    ]
    assert rows[0].index("success_rate.png") < rows[0].index("picks.png") < len(rows[0])
    assert "compute_time.png" in rows[1] and "drop_rate.png" in rows[1]
    assert "machine load" in rows[1] and "display:flex" in text


def test_report_with_oracle_only_or_no_success(tmp_path: Path) -> None:
    """ORACLE alone, or a policy that never succeeds, still gives every plot."""
    write_report([_record("oracle")], tmp_path / "oracle")
    assert all((tmp_path / "oracle" / n).stat().st_size > 0 for n in PLOT_NAMES)
    path = plot_picks([_record("random", success=False)], tmp_path / "fail")
    assert path.read_bytes().startswith(PNG_MAGIC)


def test_no_episodes_raise_value_error(tmp_path: Path) -> None:
    """An empty record list is refused by the summary and the report alike."""
    with pytest.raises(ValueError, match="no episodes to report"):
        summarize([])
    with pytest.raises(ValueError, match="no episodes to report"):
        write_report([], tmp_path)


def test_cli_exits_2_without_episodes_file(tmp_path: Path, capsys) -> None:
    """A folder without episodes.jsonl gives exit code 2 and says which file is missing."""
    assert main([str(tmp_path)]) == 2
    assert "episodes.jsonl" in capsys.readouterr().err
    assert not (tmp_path / "report.html").exists()


def test_cli_reports_on_a_run_folder(tmp_path: Path, capsys) -> None:
    """A written episodes.jsonl gives exit 0, the markdown table and the page's path."""
    for record in _run():
        append_record(tmp_path / "episodes.jsonl", record)
    assert main([str(tmp_path), "--note", "a note"]) == 0
    out = capsys.readouterr().out
    assert "| oracle (reference bound) |" in out
    assert "| random vs greedy | 2 | 4 | -50.0 pp |" in out  # the paired comparison table
    assert out.strip().endswith(str(tmp_path / "report.html"))
    assert "a note" in (tmp_path / "report.html").read_text()


def test_cli_bootstrap_flags(tmp_path: Path, capsys) -> None:
    """--resamples and --seed reach the page; a resample count below 1 is refused (exit 2)."""
    for record in _run():
        append_record(tmp_path / "episodes.jsonl", record)
    assert main([str(tmp_path), "--resamples", "50", "--seed", "3"]) == 0
    assert "scene bootstrap: 50 resamples, seed 3" in (tmp_path / "report.html").read_text()
    with pytest.raises(SystemExit) as exited:
        main([str(tmp_path), "--resamples", "0"])
    assert exited.value.code == 2
    assert "--resamples must be >= 1" in capsys.readouterr().err


def test_cli_reports_on_old_v1_records(tmp_path: Path, capsys) -> None:
    """A run recorded before schema /2 still reports; its disturbances print as dashes."""
    shutil.copy(V1_LINES, tmp_path / "episodes.jsonl")
    assert main([str(tmp_path)]) == 0
    harm = capsys.readouterr().out.split("\n\n")[1].splitlines()
    assert harm[2].startswith("| random | 0.0% |") and harm[2].endswith("| – | – | – | – |")
