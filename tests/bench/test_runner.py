"""`torc bench` pieces: scene discovery, trial seeds, argument errors, resume guard, and a tiny
real run (slow) that is resumed."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from protocol.errors import ConfigError
from services.bench.fingerprint import code_fingerprint, file_hash
from services.bench.machine import cpu_description
from services.bench.records import load_records
from services.bench.runner import (
    BenchPlan,
    _check_resume,
    _run_header,
    episode_seed,
    find_scenes,
)
from services.launch.cli import main
from services.record.mcap_file import read_recording
from services.sim.generator import GENERATOR_VERSION
from services.sim.service import SCENE_DIR

REPO = Path(__file__).resolve().parents[2]


def test_default_scenes_are_the_dataset_sorted_and_limited():
    """Without --scenes the dataset files are used in name order; --limit takes the first N."""
    paths = find_scenes(None, None)
    assert paths == sorted(paths) and all(p.name.startswith("clutter_") for p in paths)
    assert find_scenes(None, 3) == paths[:3]
    assert find_scenes(str(SCENE_DIR / "demo.json"), None) == [SCENE_DIR / "demo.json"]
    with pytest.raises(ConfigError, match="no scene files"):
        find_scenes("/nonexistent/*.json", None)


def test_trial_seeds_are_stable_and_distinct():
    """A trial's seed depends on run seed, scene and trial only (every policy gets it)."""
    assert episode_seed(0, "clutter_0001", 3) == episode_seed(0, "clutter_0001", 3)
    seeds = {episode_seed(0, f"clutter_{s:04d}", t) for s in range(40) for t in range(10)}
    assert len(seeds) == 400
    assert episode_seed(1, "clutter_0001", 3) != episode_seed(0, "clutter_0001", 3)


def test_unknown_policy_and_bad_counts_exit_2(capsys):
    """A policy the manifest does not serve is named with the available ones; exit 2."""
    assert main(["bench", "--policies", "random,gpt9", "--out", "/tmp/unused"]) == 2
    err = capsys.readouterr().err
    assert "gpt9" in err and "random" in err and "oracle" in err
    assert main(["bench", "--trials", "0"]) == 2


def test_resume_refuses_another_seed_or_perturbation(tmp_path: Path):
    """A results folder keeps one run's seed, pick budget and initial-state variation."""
    plan = BenchPlan(("random",), 1, (), tmp_path, 1, seed=0, max_picks=10)
    _check_resume(plan, "aaaa", {})
    _check_resume(plan, "aaaa", {})  # same settings: fine
    with pytest.raises(ConfigError, match="another --out"):
        _check_resume(BenchPlan(("random",), 1, (), tmp_path, 1, seed=5, max_picks=10), "aaaa", {})
    with pytest.raises(ConfigError, match="another --out"):
        _check_resume(dataclasses.replace(plan, perturb_mm=0.0), "aaaa", {})


def test_resume_refuses_other_code_unless_allowed(tmp_path: Path):
    """Episodes of other code are not pooled silently; when allowed, both are listed."""
    plan = BenchPlan(("random",), 1, (), tmp_path, 1)
    _check_resume(plan, "aaaa", {})
    with pytest.raises(ConfigError, match="--allow-code-change"):
        _check_resume(plan, "bbbb", {})
    _check_resume(dataclasses.replace(plan, allow_code_change=True), "bbbb", {})
    assert json.loads((tmp_path / "bench.json").read_text())["code"] == ["aaaa", "bbbb"]
    _check_resume(plan, "bbbb", {})  # bbbb's episodes are in the folder now


def test_resume_refuses_a_changed_scene_file_or_another_model(tmp_path: Path):
    """A scene file run before must keep its content; new scenes may join; the VLM backend
    and model are settings like the seed."""
    plan = BenchPlan(("random",), 1, (), tmp_path, 1)
    _check_resume(plan, "aaaa", {"clutter_0000": "11"})
    _check_resume(plan, "aaaa", {"clutter_0000": "11", "clutter_0001": "22"})
    assert json.loads((tmp_path / "bench.json").read_text())["scenes"] == {
        "clutter_0000": "11", "clutter_0001": "22",
    }  # fmt: skip
    with pytest.raises(ConfigError, match="clutter_0001"):
        _check_resume(plan, "aaaa", {"clutter_0001": "33"})
    with pytest.raises(ConfigError, match="another --out"):
        _check_resume(dataclasses.replace(plan, vlm_model="other"), "aaaa", {})


def test_a_folder_without_code_fingerprints_is_not_resumed_by_any_code(tmp_path: Path):
    (tmp_path / "bench.json").write_text(
        json.dumps({**_run_header(BenchPlan(("random",), 1, (), tmp_path, 1))}) + "\n"
    )
    with pytest.raises(ConfigError, match="not recorded"):
        _check_resume(BenchPlan(("random",), 1, (), tmp_path, 1), "aaaa", {})


def bench(
    scenes: Path, out: Path, trials: int, policies: str = "random,oracle", *more: str
) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "services.launch.cli", "bench", "--policies", policies,
           "--trials", str(trials), "--scenes", str(scenes), "--out", str(out), "--cells", "2",
           "--max-picks", "6", *more]  # fmt: skip
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_tiny_benchmark_writes_jsonl_and_report_and_resumes(tmp_path: Path):
    """2 scenes x RANDOM and ORACLE: one trial, then two: the second run only adds trial 1.
    VLM-SELECT, asked for too, is skipped with its reason: no VLM backend is configured.
    The second run records (`--record`): one complete MCAP file per episode it ran."""
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    for path in find_scenes(None, 2):
        shutil.copy(path, scenes / path.name)
    out = tmp_path / "run"
    first = bench(scenes, out, trials=1, policies="random,vlm_select,oracle")
    assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-2000:]
    assert (
        "skipping policy 'vlm_select': the VLM gateway is not ready (backend 'none')"
        in first.stdout + first.stderr
    )
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4
    for name in ("report.html", "success_rate.png", "picks.png", "compute_time.png"):
        assert (out / name).stat().st_size > 0
    second = bench(scenes, out, 2, "random,oracle", "--record")
    assert second.returncode == 0, second.stdout[-2000:] + second.stderr[-2000:]
    assert "4 already in" in second.stdout + second.stderr
    again = (out / "episodes.jsonl").read_text().splitlines()
    assert again[:4] == lines and len(again) == 8
    # --record: one complete recording per episode of this run, its result the recorded one
    recordings = sorted((out / "recordings").glob("*.mcap"))
    assert len(recordings) == 4, recordings
    for path in recordings:
        rec = read_recording(path)
        assert rec.complete, path
        (result,) = rec.of_type("torc.EpisodeResult", "reply")
        assert result.key.endswith("/planner/run_episode")
        assert rec.of_type("torc.StepEvent", "publication")
    records = load_records(out / "episodes.jsonl")
    assert {(r.policy, r.trial) for r in records} == {
        (p, t) for p in ("random", "oracle") for t in (0, 1)
    }
    for r in records:
        assert r.oracle_picks is not None and r.oracle_picks >= 2
        assert r.success or r.reason != "target_picked"
        assert r.versions["torc"] and r.versions["generator"] == GENERATOR_VERSION
        assert r.versions["cpu"] == cpu_description()  # the pool's own cells: this host
    assert "oracle (reference bound)" in (out / "report.html").read_text()
    header = json.loads((out / "bench.json").read_text())
    assert header == {
        "seed": 0, "max_picks": 6, "perturb_mm": 3.0, "perturb_deg": 3.0,
        "depth_noise": "none", "vlm_backend": "none", "vlm_model": "",
        "code": [code_fingerprint()],
        "scenes": {p.stem: file_hash(p) for p in sorted(scenes.glob("*.json"))},
    }  # fmt: skip
    # Trials start from different perturbed states; the policies of one trial from the same.
    states = {(r.scene, r.trial, r.policy): r.initial_state for r in records}
    for scene in {r.scene for r in records}:
        t0, t1 = (states[(scene, t, "random")] for t in (0, 1))
        assert t0 and t1 and t0 != t1
        assert states[(scene, 0, "oracle")] == t0
    assert all(r.measured_disturbances for r in records)


class PoolWithPolicies:
    """Test double of CellPool.health: policy services answer from their own health()."""

    def __init__(self, services):
        self.services = {s.name: s for s in services}

    def health(self, service: str):
        from protocol.errors import ServiceUnavailable
        from protocol.messages import HealthRequest

        if service not in self.services:
            raise ServiceUnavailable(f"nothing serves {service}")
        return self.services[service].health(HealthRequest())


def test_policies_that_are_not_ready_are_skipped_with_their_reason():
    """A policy whose service says it is not ready (a VLM without key or cache) is skipped
    with that reason; one that does not answer is skipped too; ready ones run."""
    from services.bench.runner import check_policies
    from services.planner.policies.random import RandomPolicy

    class KeylessPolicy(RandomPolicy):
        policy = "vlm_test"

        def unready_reason(self) -> str:
            return "no GEMINI_API_KEY and no cached answers"

    lines: list[str] = []
    pool = PoolWithPolicies([RandomPolicy(), KeylessPolicy()])
    ready = check_policies(pool, ("random", "vlm_test", "absent"), lines.append)  # type: ignore[arg-type]
    assert ready == ("random",)
    assert any("vlm_test" in line and "GEMINI_API_KEY" in line for line in lines)
    assert any("absent" in line and "does not answer" in line for line in lines)
