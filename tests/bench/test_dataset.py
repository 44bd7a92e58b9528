"""The dataset builder's keep/prune decisions, and the committed dataset itself."""

from __future__ import annotations

import dataclasses
import json
import threading
from pathlib import Path

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import ConfigError
from services.bench import dataset as dataset_module
from services.bench.cells import EpisodeJob
from services.bench.dataset import DatasetBuilder, DatasetPlan, build_dataset
from services.sim.generator import GENERATOR_VERSION
from services.sim.scene import Pose, Provenance, load_scene, save_scene
from services.sim.service import SCENE_DIR

DATASET = sorted(SCENE_DIR.glob("clutter_*.json"))


def result(success: bool, picks: int, reason: str = "target_picked") -> m.EpisodeResult:
    return m.EpisodeResult(
        episode_id="e", scene="s", policy="oracle", success=success, reason=reason,  # type: ignore[arg-type]
        detail="", picks=picks, drops=0, steps=[], total_s=1.0, disturbances=0,
        initial_state_hash="",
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
    """Generating the first dataset seed with the pruning check gives the committed scene:
    the same objects and target, poses equal to within what the simulator's contact model
    moves a settled pile (its last change, per-object friction, moved them < 1 um)."""
    from services.bench.pruning import ScenePruner
    from services.sim.generator import generate_scene

    committed = load_scene(DATASET[0])
    pruner = ScenePruner()
    again = generate_scene(committed.seed, accept=pruner)
    assert pruner.last_order is not None and committed.provenance is not None
    assert len(pruner.last_order) == committed.provenance.oracle_picks

    def without_poses(scene):
        objects = tuple(dataclasses.replace(o, pose=Pose((0.0, 0.0, 0.0))) for o in scene.objects)
        return dataclasses.replace(scene, objects=objects, provenance=None)

    assert without_poses(again) == without_poses(committed)
    for a, b in zip(again.objects, committed.objects, strict=True):
        assert np.allclose(a.pose.position_m, b.pose.position_m, atol=1e-5)
        assert np.allclose(a.pose.quat_wxyz, b.pose.quat_wxyz, atol=2e-3)


def test_unfiltered_split_keeps_what_the_generator_makes_without_an_oracle(
    tmp_path: Path, monkeypatch
):
    """--no-oracle-filter: every seed the generator can make is kept as it is (no pruner,
    no ORACLE episode, no cells); a seed the generator gives up on is logged and skipped."""
    demo = load_scene(SCENE_DIR / "demo.json")

    def generator_double(seed, config=None, accept=None):
        assert accept is None  # no pruning rule is consulted
        if seed == 11:
            raise ConfigError("no layout", failures=["too few objects"])
        return dataclasses.replace(demo, name=f"clutter_{seed:04d}", seed=seed)

    monkeypatch.setattr(dataset_module, "generate_scene", generator_double)
    monkeypatch.setattr(dataset_module, "CellPool", None)  # starting a cell would fail
    plan = DatasetPlan(count=2, out_dir=tmp_path, first_seed=10, oracle_filter=False)
    paths = build_dataset(plan, threading.Event(), log=lambda _line: None)
    assert [p.name for p in paths] == ["clutter_0010.json", "clutter_0012.json"]
    kept = load_scene(paths[1])
    assert kept.provenance is not None and kept.provenance.oracle_episode_picks == 0
    log = [json.loads(line) for line in (tmp_path / "dataset_log.jsonl").read_text().splitlines()]
    assert [(e["seed"], e["kept"]) for e in log] == [(10, True), (11, False), (12, True)]
    assert "too few objects" in log[1]["reason"]
