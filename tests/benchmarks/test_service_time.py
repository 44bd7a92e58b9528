"""`benchmarks.service_time`: mean service time per step over benchmark runs."""

from __future__ import annotations

import json

import pytest

from benchmarks.service_time import main


def _run(folder, policy: str, steps: list[dict[str, float]], schema: str) -> None:
    folder.mkdir()
    episodes = [
        {"schema": schema, "policy": policy, "steps": [
            {"step_s": s["step"], "service_s": {k: v for k, v in s.items() if k != "step"}}
            for s in steps
        ]}
    ]  # fmt: skip
    (folder / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in episodes))


def test_means_per_step_and_the_ratio_to_the_first_run(tmp_path, capsys):
    """Each service's mean over every step of a policy, and first / later run; an older
    record schema reads the same."""
    _run(tmp_path / "old", "random", [
        {"step": 4.0, "grasp": 1.0, "motion": 2.0}, {"step": 6.0, "grasp": 3.0, "motion": 2.0},
    ], "torc.bench.episode/1")  # fmt: skip
    _run(tmp_path / "new", "random", [{"step": 1.0, "grasp": 0.5, "motion": 0.25}], "x/2")
    assert main([str(tmp_path / "old"), str(tmp_path / "new"), "--labels", "a,b"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| random")]
    assert rows[0].startswith("| random | a | 2 | 5.000 | 2.000 | 2.000 | 0.000 |")
    assert rows[1].startswith("| random | b | 1 | 1.000 (5.00x) | 0.500 (4.00x) | 0.250 (8.00x) |")


def test_a_folder_without_episodes_is_refused_by_name(tmp_path):
    with pytest.raises(SystemExit, match=r"no episodes\.jsonl"):
        main([str(tmp_path)])
    (tmp_path / "episodes.jsonl").write_text('{"policy": "random"}\n')
    with pytest.raises(SystemExit, match=r"episodes\.jsonl:1: not an episode record"):
        main([str(tmp_path)])
