"""VLM accounting in the bench: step records keep it, old lines load, the report shows it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from protocol.errors import ConfigError
from services.bench.records import EpisodeRecord, StepTimes, append_record, load_records
from services.bench.report import markdown_summary, write_report
from services.bench.vlm_usage import vlm_rows, vlm_summaries
from tests.bench.test_records import V1_LINES, line, record
from tests.protocol.samples import step_record


def vlm_record(trial: int, fallback: str = "") -> EpisodeRecord:
    """A vlm_grasps episode: one VLM step (2 calls) and the target's own pick."""
    chose = StepTimes(0, "vlm_grasps", 3, "picked", {"policy": 4.0}, 6.0, (), 2, 1000, 60, 3.5,
                      0.004, fallback)  # fmt: skip
    target = StepTimes(1, "target", 9, "picked_target", {"grasp": 0.5}, 2.0)
    return dataclasses.replace(record(policy="vlm_grasps", trial=trial), steps=(chose, target))


def test_step_times_of_a_step_record_copy_the_vlm_usage():
    """`StepTimes.of` keeps the executive's VLM usage and fallback."""
    s = StepTimes.of(step_record())
    assert (s.vlm_calls, s.vlm_input_tokens, s.vlm_output_tokens) == (2, 1200, 80)
    assert (s.vlm_latency_s, s.vlm_cost_usd, s.fallback) == (3.5, 0.002, "random")
    assert s.disturbed_ids == (4,) and s.service_s == {"grasp": 0.4}


def test_vlm_fields_round_trip_and_older_lines_load_with_zeros(tmp_path: Path):
    """New step fields survive the JSONL; /2 lines without them and /1 lines read zeros."""
    path = tmp_path / "episodes.jsonl"
    append_record(path, vlm_record(0, "random"))
    assert load_records(path) == [vlm_record(0, "random")]
    old = line()
    for step in old["steps"]:
        assert "vlm_calls" in step
        for key in [k for k in step if k.startswith("vlm_") or k == "fallback"]:
            del step[key]
    loaded = EpisodeRecord.from_dict(old)
    assert all(s.vlm_calls == 0 and s.fallback == "" for s in loaded.steps)
    assert all(s.vlm_calls == 0 for r in load_records(V1_LINES) for s in r.steps)


def test_bad_vlm_field_is_named():
    """A negative call count is refused, naming the step's field."""
    bad = line()
    bad["steps"][0]["vlm_calls"] = -1
    with pytest.raises(ConfigError, match=r"steps\[0\]\.vlm_calls"):
        EpisodeRecord.from_dict(bad)


def test_vlm_table_per_step_of_the_policy_and_only_for_vlm_policies(tmp_path: Path):
    """Means are over the steps the policy chose; policies without VLM calls get no row."""
    records = [vlm_record(0), vlm_record(1, "random"), record(trial=0), record(trial=1)]
    (summary,) = vlm_summaries(records)
    assert summary.policy == "vlm_grasps" and summary.steps == 2
    assert (summary.calls_per_step, summary.input_tokens_per_step) == (2.0, 1000.0)
    assert summary.latency_per_step_s == 3.5 and summary.cost_per_episode_usd == 0.004
    assert vlm_rows([summary]) == [["vlm_grasps", "2.00", "1000", "60", "3.50", "0.0040", "1/2"]]
    assert "VLM calls/step" in markdown_summary(records, resamples=50)
    assert "VLM calls/step" not in markdown_summary(records[2:], resamples=50)
    page = write_report(records, tmp_path / "report", resamples=50).read_text()
    assert "<h2>VLM calls per step</h2>" in page and "0.0040" in page
    assert json.loads(vlm_record(0).to_json())["steps"][0]["vlm_calls"] == 2
