"""`torc dataset`: generate hard, solvable cluttered scenes; keep those the ORACLE solves.

For seeds from `--first-seed` upwards, each seed's scene is generated with the paper's pruning
as its target check (`pruning.ScenePruner`: occluders must be graspable, trivial scenes go),
then the ORACLE runs one episode on it with the real pipeline, every service its own process.
A scene is kept when the ORACLE retrieves the target in at least two picks; it is written as
``<out>/<name>.json`` with its generator version, seed and the ORACLE's pick counts. The
kept scenes are the first `--count` seeds that pass, so a run is reproducible from
`--first-seed` and `--count`. Every decision goes to ``<out>/dataset_log.jsonl``.

`--no-oracle-filter` keeps each seed's scene by the generator's geometric rules alone
(settled, physically consistent, a target mostly hidden from the camera): no pruning, no
ORACLE episode, so no policy had a say in which scenes are in the split.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

from protocol import messages as m
from protocol.errors import ConfigError, TorcError
from services.bench.cells import CellPool, EpisodeJob, bench_manifest
from services.bench.pruning import PruningConfig, ScenePruner
from services.launch.manifest import DEFAULT_MANIFEST
from services.launch.up import stop_on_signals
from services.sim.generator import GENERATOR_VERSION, generate_scene
from services.sim.scene import Provenance, Scene, save_scene

MAX_PICKS = 10
MAX_ATTEMPTS = 2  # an ORACLE episode ended by a service error is run once more
EPILOG = """examples:
  torc dataset --count 40 --out data/scenes                 the committed dataset
  torc dataset --count 200 --first-seed 1000 --out data/generated/split200
                                                            the larger split (not committed)
  torc dataset --count 40 --first-seed 5000 --no-oracle-filter --out data/unfiltered
                                                            the committed unfiltered split

Each kept scene is written as OUT/clutter_<seed>.json; OUT/dataset_log.jsonl says why every
seed was kept or pruned. The same --first-seed and --count give the same scenes.
"""


@dataclasses.dataclass(frozen=True)
class DatasetPlan:
    """What to build.

    Attributes:
        count: scenes to keep.
        out_dir: where kept scenes and the decision log go.
        first_seed: first generator seed tried.
        max_seeds: seeds tried at most before giving up.
        cells: cells running ORACLE episodes side by side.
        min_picks: the ORACLE must need at least this many picks with the real pipeline.
        oracle_filter: False keeps scenes by the generator's geometric rules alone.
    """

    count: int
    out_dir: Path
    first_seed: int = 0
    max_seeds: int = 400
    cells: int = 2
    min_picks: int = 2
    oracle_filter: bool = True


class DatasetBuilder:
    """Generates candidates on demand (inside the cells' threads) and keeps the good ones."""

    def __init__(self, plan: DatasetPlan, log=print) -> None:
        self.plan = plan
        self.log = log
        self.pruner = ScenePruner(config=PruningConfig(min_oracle_picks=plan.min_picks))
        self.kept: dict[int, Scene] = {}
        self.attempts: Counter[int] = Counter()  # ORACLE episodes run per seed
        self.pruned_targets: dict[int, list[str]] = {}  # seed -> targets pruned before one passed
        self.tried = 0
        self.candidates_dir = Path(tempfile.mkdtemp(prefix="torc-dataset-"))
        self._log_path = plan.out_dir / "dataset_log.jsonl"
        self._t0 = time.monotonic()

    def _note(self, seed: int, kept: bool, reason: str, **extra: object) -> None:
        line = {"seed": seed, "kept": kept, "reason": reason, **extra}
        if self.pruned_targets.get(seed):
            line["pruned_targets"] = self.pruned_targets[seed]
        with self._log_path.open("a") as f:
            f.write(json.dumps(line, sort_keys=True) + "\n")
        mark = "kept  " if kept else "pruned"
        self.log(
            f"[dataset] {len(self.kept)}/{self.plan.count} kept, {self.tried} seeds tried, "
            f"{time.monotonic() - self._t0:.0f} s | seed {seed}: {mark} {reason}"
        )

    def jobs(self) -> Iterator[EpisodeJob]:
        """ORACLE episode jobs for candidate scenes, until enough are kept or seeds run out."""
        plan = self.plan
        for seed in range(plan.first_seed, plan.first_seed + plan.max_seeds):
            if len(self.kept) >= plan.count:
                return
            self.tried += 1
            self.pruner.pruned.clear()
            try:
                scene = generate_scene(seed, accept=self.pruner)
            except ConfigError as exc:
                failures = exc.evidence.get("failures", [])
                self._note(seed, False, f"generator: {failures[-1] if failures else exc}")
                continue
            self.pruned_targets[seed] = list(self.pruner.pruned)
            order = self.pruner.last_order
            assert order is not None  # the pruner kept this target, so it found an order
            prov = Provenance(GENERATOR_VERSION, oracle_picks=len(order))
            scene = dataclasses.replace(scene, provenance=prov)
            path = self.candidates_dir / f"{scene.name}.json"
            save_scene(scene, path)
            yield EpisodeJob(scene.name, path, "oracle", 0, seed, MAX_PICKS)

    def on_done(self, job: EpisodeJob, result: m.EpisodeResult | None, error: str, ns: str) -> bool:
        """Keep or prune the scene of `job`; True to rerun it after a first service error."""
        self.attempts[job.seed] += 1
        if result is None or result.reason == "service_error":
            why = error or (result.detail if result else "")
            if self.attempts[job.seed] < MAX_ATTEMPTS:
                self.log(f"[dataset] seed {job.seed}: service error, running it again: {why}")
                return True
            self._note(job.seed, False, f"ORACLE episode hit service errors twice: {why}")
            return False
        if not result.success:
            self._note(job.seed, False, f"ORACLE episode failed: {result.reason} {result.detail}")
            return False
        if result.picks < self.plan.min_picks:
            self._note(job.seed, False, f"ORACLE succeeded in {result.picks} pick(s): trivial")
            return False
        scene = Scene.from_dict(json.loads(job.scene_path.read_text()))
        assert scene.provenance is not None
        prov = dataclasses.replace(scene.provenance, oracle_episode_picks=result.picks)
        self.kept[job.seed] = dataclasses.replace(scene, provenance=prov)
        save_scene(self.kept[job.seed], self.plan.out_dir / f"{scene.name}.json")
        self._note(
            job.seed, True, f"ORACLE picked the target in {result.picks} picks",
            oracle_picks=prov.oracle_picks, episode_s=round(result.total_s, 1),
        )  # fmt: skip
        return False

    def unfiltered(self, stop: threading.Event) -> list[Path]:
        """Keep every seed's scene that the generator can make, up to `count`; no ORACLE."""
        plan = self.plan
        for seed in range(plan.first_seed, plan.first_seed + plan.max_seeds):
            if len(self.kept) >= plan.count or stop.is_set():
                break
            self.tried += 1
            try:
                scene = generate_scene(seed)
            except ConfigError as exc:
                failures = exc.evidence.get("failures", [])
                self._note(seed, False, f"generator: {failures[-1] if failures else exc}")
                continue
            scene = dataclasses.replace(scene, provenance=Provenance(GENERATOR_VERSION))
            self.kept[seed] = scene
            save_scene(scene, plan.out_dir / f"{scene.name}.json")
            self._note(seed, True, "geometric rules only (no ORACLE filter)")
        return self.finish()

    def finish(self) -> list[Path]:
        """Keep the first `count` kept scenes (by seed), delete later extras; their paths."""
        seeds = sorted(self.kept)
        for seed in seeds[self.plan.count :]:  # cells still busy when the count was reached
            (self.plan.out_dir / f"{self.kept[seed].name}.json").unlink(missing_ok=True)
            self._note(seed, False, f"passed, but {self.plan.count} lower seeds passed too")
        return [self.plan.out_dir / f"{self.kept[s].name}.json" for s in seeds[: self.plan.count]]


def build_dataset(plan: DatasetPlan, stop: threading.Event, log=print) -> list[Path]:
    """Build the dataset `plan` describes; returns the written scene files."""
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    builder = DatasetBuilder(plan, log)
    if not plan.oracle_filter:
        paths = builder.unfiltered(stop)
        log(f"[dataset] wrote {len(paths)} unfiltered scenes to {plan.out_dir}")
        return paths
    log(f"[dataset] starting {plan.cells} cell(s); logs in {builder.candidates_dir / 'logs'}")
    manifest = bench_manifest(DEFAULT_MANIFEST, scene_dir=builder.candidates_dir)
    with CellPool(plan.cells, manifest, builder.candidates_dir / "logs", "dataset") as pool:
        pool.run(builder.jobs(), builder.on_done, stop)
    paths = builder.finish()
    log(f"[dataset] wrote {len(paths)} scenes to {plan.out_dir} ({builder.tried} seeds tried)")
    return paths


def add_dataset_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc dataset`."""
    parser.add_argument("--count", type=int, default=40, help="scenes to keep (default 40)")
    parser.add_argument(
        "--out", type=Path, default=Path("data/generated"),
        help="output folder (default data/generated; the committed 40 are in data/scenes)",
    )  # fmt: skip
    parser.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    parser.add_argument("--max-seeds", type=int, default=400, help="seeds tried at most")
    parser.add_argument("--cells", type=int, default=2, help="ORACLE cells side by side")
    parser.add_argument(
        "--min-picks", type=int, default=2, help="the ORACLE must need this many picks"
    )
    parser.add_argument(
        "--no-oracle-filter", dest="oracle_filter", action="store_false",
        help="keep scenes by the generator's geometric rules alone (no pruning, no ORACLE run)",
    )  # fmt: skip


def cmd_dataset(args: argparse.Namespace) -> int:
    """Generate, prune and verify scenes; exit 1 when fewer than --count were kept."""
    if args.count < 1 or args.cells < 1 or args.max_seeds < 1:
        print("error: --count, --cells and --max-seeds must be >= 1", file=sys.stderr)
        return 2
    plan = DatasetPlan(
        count=args.count, out_dir=args.out, first_seed=args.first_seed,
        max_seeds=args.max_seeds, cells=args.cells, min_picks=args.min_picks,
        oracle_filter=args.oracle_filter,
    )  # fmt: skip
    with stop_on_signals() as stop:
        try:
            paths = build_dataset(plan, stop)
        except TorcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    if stop.is_set():
        print("[dataset] interrupted", file=sys.stderr)
        return 130
    if len(paths) < plan.count:
        print(f"error: only {len(paths)} of {plan.count} scenes passed", file=sys.stderr)
        return 1
    return 0
