"""The per-episode JSONL: round trip, torn last lines, resume keys, bad lines, old schema."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from protocol.errors import ConfigError
from services.bench.records import (
    SCHEMA,
    SCHEMA_V1,
    EpisodeRecord,
    StepTimes,
    append_record,
    drop_torn_tail,
    finished_keys,
    load_records,
)

V1_LINES = Path(__file__).parent / "data" / "episodes_v1.jsonl"  # two lines of a real /1 run


def record(scene: str = "s1", policy: str = "random", trial: int = 0) -> EpisodeRecord:
    step = StepTimes(0, policy, 3, "picked", {"sim": 1.0, "grasp": 0.5, "motion": 0.25}, 2.0)
    moved = StepTimes(1, policy, 5, "picked_target", {"sim": 1.0, "grasp": 0.5}, 2.0, (2, 4),
                      object_name="red_mug_5", believed_target_id=5)  # fmt: skip
    return EpisodeRecord(
        scene=scene, policy=policy, trial=trial, seed=7, success=True, reason="target_picked",
        detail="", picks=2, drops=0, oracle_picks=2, episode_s=4.0, steps=(step, moved),
        versions={"torc": "0.1.0"}, cell="bench-0", disturbances=2,
        initial_state="9f3a0c0123456789",
    )  # fmt: skip


def line(**changes) -> dict:
    """`record()` as a parsed /2 line, with top-level fields replaced (None deletes one)."""
    raw = json.loads(record().to_json())
    raw.update(changes)
    return {k: v for k, v in raw.items() if v is not None}


def test_records_round_trip_and_compute_time(tmp_path: Path):
    """Appended records load back equal; compute time leaves the simulator out."""
    path = tmp_path / "episodes.jsonl"
    a, b = record(trial=0), record(policy="oracle", trial=1)
    append_record(path, a)
    append_record(path, b)
    assert load_records(path) == [a, b]
    assert load_records(path)[0].steps[1].disturbed_ids == (2, 4)
    assert load_records(path)[0].steps[1].object_name == "red_mug_5"
    assert load_records(path)[0].steps[1].believed_target_id == 5
    assert json.loads(a.to_json())["schema"] == SCHEMA == "torc.bench.episode/2"
    assert a.compute_s == pytest.approx(1.25)  # 0.5 + 0.25 + 0.5, sim excluded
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


def test_old_v1_lines_load_with_defaults() -> None:
    """Lines of a real /1 run load; the new fields take their defaults and the record keeps
    its /1 schema, so disturbances read as not measured."""
    old = load_records(V1_LINES)
    assert [(r.scene, r.policy) for r in old] == [
        ("clutter_0014", "random"),
        ("clutter_0020", "dg_select"),
    ]
    for r in old:
        assert (r.disturbances, r.initial_state, r.schema) == (0, "", SCHEMA_V1)
        assert not r.measured_disturbances
        assert all(s.disturbed_ids == () for s in r.steps)
    assert record().measured_disturbances


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"disturbances": None}, "disturbances"),  # required in /2
        ({"disturbances": -1}, "disturbances"),
        ({"disturbances": "2"}, "disturbances"),
        ({"disturbances": True}, "disturbances"),
        ({"initial_state": None}, "initial_state"),
        ({"initial_state": "not-hex"}, "initial_state"),
        ({"initial_state": 12}, "initial_state"),
        ({"initial_state": "9F3A0C0123456789"}, "initial_state"),  # not lowercase
        ({"initial_state": "9f3a"}, "initial_state"),  # not 16 digits
        ({"picks": "many"}, "picks"),
        ({"picks": 2.9}, "picks"),  # would have become 2
        ({"trial": True}, "trial"),
        ({"success": "false"}, "success"),  # bool("false") is True
        ({"success": 1}, "success"),
        ({"episode_s": float("nan")}, "episode_s"),
        ({"scene": None}, "scene"),
        ({"scene": 7}, "scene"),
    ],
)
def test_bad_v2_fields_are_named(changes: dict, field: str) -> None:
    """A /2 line with a missing or ill-typed field raises ConfigError whose `field` names it."""
    with pytest.raises(ConfigError, match=field) as caught:
        EpisodeRecord.from_dict(line(**changes))
    assert caught.value.evidence["field"] == field


@pytest.mark.parametrize("ids", [[0], [3, 3], ["3"], 3, None])
def test_bad_disturbed_ids_name_their_step(ids) -> None:
    """Object 0, a repeated id, a non-integer, a non-list or a missing list (in /2) raise
    ConfigError naming steps[1].disturbed_ids."""
    raw = line()
    if ids is None:
        del raw["steps"][1]["disturbed_ids"]
    else:
        raw["steps"][1]["disturbed_ids"] = ids
    with pytest.raises(ConfigError) as caught:
        EpisodeRecord.from_dict(raw)
    assert caught.value.evidence["field"] == "steps[1].disturbed_ids"


def test_an_unknown_schema_lists_the_readable_ones() -> None:
    """A line of another schema is refused, and the error names both readable schemas."""
    with pytest.raises(ConfigError, match=r"episode/1.*episode/2"):
        EpisodeRecord.from_dict(line(schema="torc.bench.episode/3"))
