"""The dataset builder's keep/prune decisions, and the committed dataset itself."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from protocol import messages as m
from services.bench.cells import EpisodeJob
from services.bench.dataset import DatasetBuilder, DatasetPlan
from services.sim.generator import GENERATOR_VERSION
from services.sim.scene import Provenance, load_scene, save_scene
from services.sim.service import SCENE_DIR

DATASET = sorted(SCENE_DIR.glob("clutter_*.json"))


def result(success: bool, picks: int, reason: str = "target_picked") -> m.EpisodeResult:
    return m.EpisodeResult(
        episode_id="e", scene="s", policy="oracle", success=success, reason=reason,  # type: ignore[arg-type]
        detail="", picks=picks, drops=0, steps=[], total_s=1.0,
    )  # fmt: skip


def test_keeps_only_oracle_successes_in_two_or_more_picks(tmp_path: Path):
    """Failures and one-pick successes are pruned; kept scenes get the episode's pick count,
    and only the first `count` seeds stay on disk."""
    demo = load_scene(SCENE_DIR / "demo.json")
    builder = DatasetBuilder(DatasetPlan(count=2, out_dir=tmp_path), log=lambda _line: None)
    jobs = {}
    for seed in range(5):
        scene = dataclasses.replace(
            demo, name=f"clutter_{seed:04d}", seed=seed,
            provenance=Provenance(GENERATOR_VERSION, oracle_picks=3),
        )  # fmt: skip
        path = tmp_path / f"candidate_{seed}.json"
        save_scene(scene, path)
        jobs[seed] = EpisodeJob(scene.name, path, "oracle", 0, seed, 10)
    builder.on_done(jobs[0], result(False, 4, "step_failed"), "", "c0")
    builder.on_done(jobs[1], result(True, 1), "", "c0")
    builder.on_done(jobs[3], result(True, 4), "", "c1")
    builder.on_done(jobs[2], result(True, 3), "", "c0")
    builder.on_done(jobs[4], result(True, 2), "", "c1")
    builder.on_done(jobs[4], None, "ServiceUnavailable: x", "c1")  # no result: not kept again
    paths = builder.finish()
    assert [p.name for p in paths] == ["clutter_0002.json", "clutter_0003.json"]
    assert not (tmp_path / "clutter_0004.json").exists()
    kept = load_scene(paths[0])
    assert kept.provenance == Provenance(GENERATOR_VERSION, 3, 3)
    log = [json.loads(line) for line in (tmp_path / "dataset_log.jsonl").read_text().splitlines()]
    assert [(d["seed"], d["kept"]) for d in log] == [
        (0, False), (1, False), (3, True), (2, True), (4, True), (4, False), (4, False)
    ]  # fmt: skip
    assert "lower seeds passed" in log[-1]["reason"]


@pytest.mark.skipif(not DATASET, reason="no committed dataset")
def test_committed_dataset_scenes_are_hard_and_reproducible():
    """40 scene files, each from the current generator with its seed, 8-20 objects, and an
    ORACLE that needed two or more picks."""
    assert len(DATASET) == 40
    for path in DATASET:
        scene = load_scene(path)
        assert scene.provenance is not None and scene.provenance.generator == GENERATOR_VERSION
        assert scene.name == path.stem == f"clutter_{scene.seed:04d}"
        assert 8 <= len(scene.objects) <= 20
        assert scene.provenance.oracle_picks >= 2 and scene.provenance.oracle_episode_picks >= 2


@pytest.mark.skipif(not DATASET, reason="no committed dataset")
def test_first_committed_scene_regenerates_from_its_seed():
    """Generating the first dataset seed with the pruning check gives the committed scene."""
    from services.bench.pruning import ScenePruner
    from services.sim.generator import generate_scene

    committed = load_scene(DATASET[0])
    pruner = ScenePruner()
    again = generate_scene(committed.seed, accept=pruner)
    assert pruner.last_order is not None and committed.provenance is not None
    assert len(pruner.last_order) == committed.provenance.oracle_picks
    assert dataclasses.replace(again, provenance=committed.provenance) == committed
