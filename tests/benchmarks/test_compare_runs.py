"""`benchmarks.compare_runs`: a stopped run against the same episodes of a full one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from benchmarks.compare_runs import main
from services.bench.records import EpisodeRecord, StepTimes


def _episode(scene: int, trial: int, outcomes: list[str]) -> EpisodeRecord:
    steps = tuple(
        StepTimes(step=k, policy="random", object_id=k + 1, outcome=o, service_s={}, step_s=1.0)
        for k, o in enumerate(outcomes)
    )
    return EpisodeRecord(
        scene=f"s{scene:02d}", policy="random", trial=trial, seed=trial, success=True,
        reason="target_picked", detail="", picks=len(outcomes), drops=0, oracle_picks=None,
        episode_s=1.0, steps=steps,
    )  # fmt: skip


def _write(folder: Path, records: list[EpisodeRecord]) -> Path:
    folder.mkdir()
    (folder / "episodes.jsonl").write_text("".join(r.to_json() + "\n" for r in records))
    return folder


def test_paired_keeps_the_episodes_both_runs_hold_and_counts_step_outcomes(tmp_path, capsys):
    full = _write(
        tmp_path / "full",
        [_episode(s, t, ["picked", "picked_target"]) for s in range(2) for t in range(3)],
    )
    stopped = _write(
        tmp_path / "stopped",
        [_episode(0, 0, ["dropped", "picked_target"]), _episode(1, 0, ["picked_target"])],
    )
    assert main([str(full), str(stopped), "--labels", "a,b", "--paired"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"runs: a = {full} (2 episodes), b = {stopped} (2 episodes)")
    assert "| policy | steps | dropped | picked | picked_target |" in out
    assert "| random@a | 4 | 0 (0.0%) | 2 (50.0%) | 2 (50.0%) |" in out
    assert "| random@b | 3 | 1 (33.3%) | 0 (0.0%) | 2 (66.7%) |" in out

    assert main([str(full), str(stopped), "--labels", "a,b"]) == 0
    assert "a = " + str(full) + " (6 episodes)" in capsys.readouterr().out


def test_the_last_line_counts_the_episodes_that_went_the_same_way(tmp_path, capsys):
    """Same objects and outcomes, other times: the same; another outcome: named."""
    before = _write(
        tmp_path / "before",
        [_episode(0, 0, ["picked", "picked_target"]), _episode(1, 0, ["picked_target"])],
    )
    slower = _episode(0, 0, ["picked", "picked_target"])
    slower = dataclasses.replace(slower, episode_s=9.0)
    after = _write(
        tmp_path / "after",
        [slower, _episode(1, 0, ["dropped", "picked_target"]), _episode(2, 0, ["picked"])],
    )
    assert main([str(before), str(after)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == "episodes that went the same way: 1 of 2; differing: s01/random/t0"


def test_runs_on_different_cpus_are_said_to_be_so(tmp_path, capsys):
    """Records naming other CPUs get a last line that names both; the same CPU, none."""
    here = dataclasses.replace(_episode(0, 0, ["picked_target"]), versions={"cpu": "A; x86_64"})
    there = dataclasses.replace(here, versions={"cpu": "B; x86_64; avx512"})
    a = _write(tmp_path / "a", [here])
    b = _write(tmp_path / "b", [there])
    same = _write(tmp_path / "same", [here])
    assert main([str(a), str(b), "--labels", "x,y"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith(
        "the runs were made on different CPUs (x: A; x86_64; y: B; x86_64; avx512)"
    )
    assert main([str(a), str(same)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("episodes that went")
