"""The per-episode JSONL: round trip, torn last lines, resume keys, bad lines."""

from __future__ import annotations

from pathlib import Path

import pytest

from protocol.errors import ConfigError
from services.bench.records import (
    EpisodeRecord,
    StepTimes,
    append_record,
    drop_torn_tail,
    finished_keys,
    load_records,
)


def record(scene: str = "s1", policy: str = "random", trial: int = 0) -> EpisodeRecord:
    step = StepTimes(0, policy, 3, "picked", {"sim": 1.0, "grasp": 0.5, "motion": 0.25}, 2.0)
    return EpisodeRecord(
        scene=scene, policy=policy, trial=trial, seed=7, success=True, reason="target_picked",
        detail="", picks=2, drops=0, oracle_picks=2, episode_s=4.0, steps=(step, step),
        versions={"torc": "0.1.0"}, cell="bench-0",
    )  # fmt: skip


def test_records_round_trip_and_compute_time(tmp_path: Path):
    """Appended records load back equal; compute time leaves the simulator out."""
    path = tmp_path / "episodes.jsonl"
    a, b = record(trial=0), record(policy="oracle", trial=1)
    append_record(path, a)
    append_record(path, b)
    assert load_records(path) == [a, b]
    assert a.compute_s == pytest.approx(1.5)  # (0.5 + 0.25) x 2 steps, sim excluded
    assert finished_keys([a, b]) == {("s1", "random", 0), ("s1", "oracle", 1)}


def test_a_torn_last_line_is_ignored_then_cut(tmp_path: Path):
    """A crash mid-write leaves half a line: loading skips it, drop_torn_tail removes it,
    and the next append starts on a fresh line."""
    path = tmp_path / "episodes.jsonl"
    append_record(path, record(trial=0))
    with path.open("a") as f:
        f.write(record(trial=1).to_json()[:40])
    assert [r.trial for r in load_records(path)] == [0]
    assert drop_torn_tail(path) and not drop_torn_tail(path)
    append_record(path, record(trial=2))
    assert [r.trial for r in load_records(path)] == [0, 2]


def test_a_bad_line_names_its_number(tmp_path: Path):
    """A corrupt line in the middle raises ConfigError with the line number."""
    path = tmp_path / "episodes.jsonl"
    append_record(path, record())
    with path.open("a") as f:
        f.write('{"schema": "torc.bench.episode/1", "scene": 1}\n')
    with pytest.raises(ConfigError, match=":2:"):
        load_records(path)
    assert load_records(tmp_path / "missing.jsonl") == []
