"""`torc bench`: every chosen policy on every scene for N trials, in cells side by side.

Each episode is a fresh reset of its scene in a cell where every service is its own process.
Finished episodes are appended to ``<out>/episodes.jsonl`` as they end; rerunning the same
command skips them, so a crashed or interrupted run resumes where it stopped. At the end the
report (`report.py`) is written beside the JSONL.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import threading
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import mujoco

from protocol import keys as K
from protocol import messages as m
from protocol.errors import ConfigError, TorcError
from services.bench.announce import CellInfo
from services.bench.cells import CellPool, EpisodeJob, bench_manifest
from services.bench.fingerprint import code_fingerprint, file_hash
from services.bench.machine import cpu_description
from services.bench.progress import Progress, hms
from services.bench.records import (
    EpisodeRecord,
    StepTimes,
    append_record,
    drop_torn_tail,
    finished_keys,
    load_records,
)
from services.bench.report import markdown_summary, write_report
from services.common.service import VERSION
from services.console.launch import DEFAULT_PORT as CONSOLE_PORT
from services.console.launch import with_console, without
from services.launch import flags
from services.launch.manifest import Manifest, load_manifest
from services.launch.secure import add_secure_arg
from services.launch.up import DEFAULT_MANIFEST, manifest_path, stop_on_signals
from services.perception.backends import (
    add_segmentation_arg,
    perception_flags,
    with_perception_flags,
)
from services.planner.policies.oracle import reference_pick_count
from services.sim.perturb import BENCH_SHIFT_M, BENCH_YAW_DEG
from services.sim.scene import Scene, load_scene
from services.sim.service import SCENE_DIR
from services.sim.variation import add_variation_args, sim_flags, variation_configs
from services.vlm_gateway.config import add_vlm_args, vlm_flags, with_vlm_flags

EPILOG = """examples:
  torc bench --trials 2 --limit 5             RANDOM and ORACLE, first 5 dataset scenes
  torc bench --policies random --out out/r    one policy into its own folder
  torc bench                                  the paper's run: 40 scenes x 10 trials
  torc bench --scenes data/unfiltered         the unfiltered split (no ORACLE filter)
  torc bench --perturb-mm 0 --perturb-deg 0   every trial from the exact scene file

Results: DIR/episodes.jsonl (one line per episode), DIR/report.html with the summary
table and the plots (success_rate.png, picks.png, compute_time.png, drop_rate.png),
service logs in DIR/logs/, with --record one MCAP file per episode in DIR/recordings/
(`torc replay FILE`). Rerun the same command to resume an interrupted run: finished
episodes are skipped. ORACLE reads privileged simulator state: it is a reference bound.
"""
DEFAULT_SCENES = "clutter_*.json"  # the committed dataset in data/scenes/
MAX_ATTEMPTS = 2  # an episode ended by a service error is run once more before it is recorded
REPO_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class BenchPlan:
    """One benchmark run.

    Attributes:
        policies: selection policies, in report order.
        trials: episodes per scene and policy.
        scene_paths: scene files, in run order.
        out_dir: JSONL, report, logs.
        cells: cells side by side.
        seed: run seed; episode seeds derive from it, the scene and the trial.
        max_picks: pick budget per episode.
        perturb_mm: half-range of each object's planar shift per trial [mm]
            (`services.sim.perturb`); on by default so that trials are independent.
        perturb_deg: half-range of each object's yaw per trial [deg].
        depth_noise: the simulated camera's depth model ("none" or "kinect").
        allow_code_change: resume a folder whose episodes other code made (the header
            then lists every code fingerprint that contributed).
        vlm_backend: the gateway's backend ("none" when not given).
        vlm_model: the gateway's model ("" for the backend's default).
        record: record each episode to ``<out_dir>/recordings/<episode id>.mcap``
            (`torc replay` plays one back).
        connect: join this router instead of starting one; cells that hosts announce on
            it (`torc cell`) run episodes too.
        listen: the router started here listens on this endpoint (e.g. tcp/0.0.0.0:7447)
            and hosts' cells may join it; None: a loopback router for this run's cells only.
        secure: a host folder of ``torc secure init``: TLS and this host's logins.
        console_port: the console's port for HUMAN episodes.
        segmentation: perception's backend ("gt", "classical" or "remote").
        grounding: how perception finds the target without ids ("words" or "vlm").
    """

    policies: tuple[str, ...]
    trials: int
    scene_paths: tuple[Path, ...]
    out_dir: Path
    cells: int
    seed: int = 0
    max_picks: int = 10
    perturb_mm: float = BENCH_SHIFT_M * 1000.0
    perturb_deg: float = BENCH_YAW_DEG
    depth_noise: str = "none"
    allow_code_change: bool = False
    vlm_backend: str = "none"
    vlm_model: str = ""
    record: bool = False
    connect: str | None = None
    listen: str | None = None
    secure: str | None = None
    console_port: int = CONSOLE_PORT
    segmentation: str = "gt"
    grounding: str = "words"

    @property
    def hosts_join(self) -> bool:
        """Whether cells other hosts announce may run this plan's episodes (never for
        HUMAN: one expert at this host's console answers the episodes one by one)."""
        return (self.connect or self.listen) is not None and K.HUMAN not in self.policies

    @property
    def sim_flags(self) -> tuple[str, ...]:
        """The simulator flags of every cell: this plan's perturbation and depth noise."""
        return sim_flags(argparse.Namespace(**{
            "perturb_mm": self.perturb_mm, "perturb_deg": self.perturb_deg,
            "depth_noise": self.depth_noise,
        }))  # fmt: skip

    @property
    def perception_flags(self) -> tuple[str, ...]:
        """The perception flags of every cell: this plan's segmentation and grounding."""
        return perception_flags(
            argparse.Namespace(segmentation=self.segmentation, grounding=self.grounding)
        )

    @property
    def jsonl(self) -> Path:
        return self.out_dir / "episodes.jsonl"


def episode_seed(run_seed: int, scene: str, trial: int) -> int:
    """Seed of one trial: the same for every policy (paired comparison), stable across runs."""
    return zlib.crc32(f"{run_seed}/{scene}/{trial}".encode())


def find_scenes(spec: str | None, limit: int | None) -> list[Path]:
    """Scene files from a folder, a glob or one file (default: data/scenes/clutter_*.json),
    sorted by name, the first `limit` of them."""
    if spec is None:
        paths = sorted(SCENE_DIR.glob(DEFAULT_SCENES))
    else:
        p = Path(spec)
        if p.is_dir():
            paths = sorted(p.glob("*.json"))
        elif p.is_file():
            paths = [p]
        else:
            paths = sorted(Path(g) for g in glob.glob(spec))
    if not paths:
        raise ConfigError(f"no scene files match {spec or str(SCENE_DIR / DEFAULT_SCENES)!r}")
    return paths[:limit] if limit is not None else paths


def scene_folder(paths: tuple[Path, ...]) -> Path:
    """The one folder that holds every scene file of a run (the cells' simulators look
    scene names up there).

    Raises:
        ConfigError: the files lie in more than one folder.
    """
    folders = sorted({p.resolve().parent for p in paths})
    if len(folders) != 1:
        raise ConfigError(
            f"a bench run takes scenes from one folder, these come from {len(folders)}: "
            "run each folder separately", folders=[str(f) for f in folders],
        )  # fmt: skip
    return folders[0]


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT, capture_output=True,
            text=True, timeout=5, check=False,
        )  # fmt: skip
    except OSError:
        return ""
    return out.stdout.strip()


def _record(
    job: EpisodeJob, result: m.EpisodeResult, oracle: int | None, versions, ns
) -> EpisodeRecord:
    steps = tuple(StepTimes.of(s) for s in result.steps)
    return EpisodeRecord(
        scene=job.scene, policy=job.policy, trial=job.trial, seed=job.seed,
        success=result.success, reason=result.reason, detail=result.detail,
        picks=result.picks, drops=result.drops, oracle_picks=oracle,
        episode_s=result.total_s, steps=steps, versions=versions, cell=ns,
        disturbances=result.disturbances, initial_state=result.initial_state_hash,
    )  # fmt: skip


def check_policies(pool: CellPool, policies: tuple[str, ...], log) -> tuple[str, ...]:
    """The policies that are ready; the others are skipped with the reason their service gives
    (e.g. a VLM policy without an API key or cached answers)."""
    ready = []
    for name in policies:
        try:
            health = pool.health(K.policy_service(name))
        except TorcError as exc:
            log(f"[bench] skipping policy {name!r}: its service does not answer ({exc})")
            continue
        if health.detail.get("ready", "yes") != "yes":
            log(f"[bench] skipping policy {name!r}: {health.detail.get('why', 'not ready')}")
            continue
        ready.append(name)
    return tuple(ready)


def _run_header(plan: BenchPlan) -> dict[str, object]:
    """The settings every episode of one results folder must share (the segmentation and
    grounding only when not the default, so that folders from before them still resume)."""
    header: dict[str, object] = {
        "seed": plan.seed, "max_picks": plan.max_picks, "perturb_mm": plan.perturb_mm,
        "perturb_deg": plan.perturb_deg, "depth_noise": plan.depth_noise,
        "vlm_backend": plan.vlm_backend, "vlm_model": plan.vlm_model,
    }  # fmt: skip
    if plan.segmentation != "gt":
        header["segmentation"] = plan.segmentation
    if plan.grounding != "words":
        header["grounding"] = plan.grounding
    return header


def _check_resume(plan: BenchPlan, code: str, scenes: dict[str, str]) -> None:
    """Refuse to mix runs with other settings, scene files or (unless allowed) other code in
    one folder.

    `bench.json` holds the settings, the list of code fingerprints
    (`services.bench.fingerprint`) whose episodes are in the folder, and the content hash
    of every scene file run so far (`scenes`: name -> hash; more scenes may join later).
    """
    path = plan.out_dir / "bench.json"
    header = _run_header(plan)
    codes, known = [code], dict(scenes)
    if path.exists():
        old = json.loads(path.read_text())
        old_codes, old_scenes = old.pop("code", None), old.pop("scenes", {})
        if old != header:
            raise ConfigError(
                f"{plan.out_dir} holds a run with {old}; this one has {header}: "
                "use another --out or the same settings"
            )
        changed = sorted(n for n, h in scenes.items() if old_scenes.get(n, h) != h)
        if changed:
            raise ConfigError(
                f"{plan.out_dir} holds episodes of other versions of scene files {changed}: "
                "use another --out"
            )
        if code not in (old_codes or []) and not plan.allow_code_change:
            raise ConfigError(
                f"{plan.out_dir} holds episodes of other code (fingerprint "
                f"{', '.join(old_codes or ['not recorded'])}; this code is {code}): use "
                "another --out, or --allow-code-change to pool them (each record names "
                "its git commit)"
            )
        codes = (old_codes or []) + [c for c in codes if c not in (old_codes or [])]
        known = {**old_scenes, **scenes}
    path.write_text(json.dumps({**header, "code": codes, "scenes": known}) + "\n")


def run_bench(plan: BenchPlan, manifest: Manifest, stop: threading.Event, log=print) -> Path:
    """Run what `plan` asks (skipping finished episodes) and write the report; its path."""
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    code = code_fingerprint()
    scene_dir = scene_folder(plan.scene_paths)
    hashes = {p.stem: file_hash(p) for p in plan.scene_paths}
    _check_resume(plan, code, hashes)
    if drop_torn_tail(plan.jsonl):
        log(f"[bench] cut a torn last line from {plan.jsonl} (an interrupted write)")
    scenes = [load_scene(p) for p in plan.scene_paths]
    oracle_picks = {s.name: _reference_picks(s) for s in scenes}
    done = finished_keys(load_records(plan.jsonl))
    jobs = [
        EpisodeJob(s.name, p.resolve(), policy, trial, episode_seed(plan.seed, s.name, trial),
                   plan.max_picks)
        for trial in range(plan.trials)
        for s, p in zip(scenes, plan.scene_paths, strict=True)
        for policy in plan.policies
    ]  # fmt: skip
    todo = [j for j in jobs if (j.scene, j.policy, j.trial) not in done]
    log(
        f"[bench] {len(scenes)} scenes x {plan.trials} trials x {len(plan.policies)} policies "
        f"= {len(jobs)} episodes; {len(jobs) - len(todo)} already in {plan.jsonl}, "
        f"{len(todo)} to run in {plan.cells} cell(s)"
        + (" and the cells other hosts announce" if plan.hosts_join else "")
    )
    where = ""  # the other hosts' cells this run used, for the report's notes
    if todo:
        versions = {
            "torc": VERSION, "mujoco": mujoco.__version__, "git": _git_commit(), "code": code,
        }  # fmt: skip
        gen = {s.name: s.provenance.generator if s.provenance else "hand-built" for s in scenes}
        local_cpu = cpu_description()
        t0 = time.monotonic()
        # HUMAN: one expert at one console answers the episodes one after another.
        human = K.HUMAN in plan.policies
        cells = 1 if human else min(plan.cells, len(todo))
        cell_manifest = bench_manifest(manifest, plan.sim_flags, scene_dir)
        cell_manifest = with_perception_flags(cell_manifest, plan.perception_flags)
        if not human:
            cell_manifest = without(cell_manifest, K.policy_service(K.HUMAN))
        cell_manifest, console = with_console(cell_manifest, plan.console_port, human)
        recordings = plan.out_dir / "recordings" if plan.record else None

        def admit(cell: CellInfo) -> str:
            return cell.mismatch(code, plan.sim_flags, hashes, plan.policies, plan.perception_flags)

        pool = CellPool(
            cells, cell_manifest, plan.out_dir / "logs", record_dir=recordings,
            connect=plan.connect, listen=_host_port(plan.listen), secure=plan.secure,
            admit=admit if plan.hosts_join else None, log=log,
        )  # fmt: skip
        with pool:
            log(f"[bench] {cells} cell(s) up in {time.monotonic() - t0:.0f} s")
            if plan.hosts_join:
                log(f"[bench] cells of other hosts join with `torc cell --connect {_public(pool)}`")
            if console:
                log(f"[bench] HUMAN episodes: choose each object at {console}")
            ready = check_policies(pool, plan.policies, log)
            todo = [j for j in todo if j.policy in ready]
            wanted = sum(j.policy in ready for j in jobs)
            progress = Progress(wanted, wanted - len(todo), (j.policy for j in todo), cells)

            attempts: Counter[EpisodeJob] = Counter()
            used: dict[str, str] = {}  # namespace -> its host ("" here) of every cell used

            def on_done(job: EpisodeJob, result: m.EpisodeResult | None, error: str, ns: str):
                """Record the episode; True (run it again) after a first infrastructure error."""
                name = f"{job.scene} {job.policy} t{job.trial}"
                attempts[job] += 1
                infra = result is None or result.reason == "service_error"
                if infra and attempts[job] < MAX_ATTEMPTS:
                    why = error or (result.detail if result else "")
                    progress.note(f"{name}: service error, running it again: {why}")
                    return True
                if result is None:
                    text = f"{name}: not recorded, the cell failed: {error}"
                    progress.episode(text, False, job.policy, error=True)
                    return False
                progress.cells = len(pool.cells)
                cell = next((c for c in pool.cells if c.ns == ns), None)
                used[ns] = cell.host if cell else ""
                # A host's cell names its CPU; the pool's own run here; one gone: unknown.
                cpu = "" if cell is None else cell.info.cpu if cell.info else local_cpu
                v = {**versions, "generator": gen[job.scene], "cpu": cpu or "unknown"}
                append_record(plan.jsonl, _record(job, result, oracle_picks[job.scene], v, ns))
                what = "success" if result.success else f"failure ({result.reason})"
                progress.episode(
                    f"{name}: {what}, {result.picks} picks, {result.total_s:.0f} s",
                    result.success, job.policy, result.total_s,
                )  # fmt: skip
                return False

            pool.run(todo, on_done, stop)
        ran = progress.ran
        log(f"[bench] this run: {ran} episodes in {hms(time.monotonic() - t0)} wall")
        hosts = sorted({h for h in used.values() if h})
        where = f" and {len(used) - cells} on {', '.join(hosts)}" if hosts else ""
    records = load_records(plan.jsonl)
    if not records:
        raise ConfigError("no episodes recorded; nothing to report")
    notes = [
        f"run seed {plan.seed}, pick budget {plan.max_picks}, {plan.cells} cell(s) on "
        f"{os.cpu_count()} CPU cores{where}",
        "computation time = perception + grasp + policy + motion planning per step "
        "(simulation and execution excluded)",
    ]
    html = write_report(records, plan.out_dir, notes=notes)
    print(markdown_summary(records))
    log(f"[bench] report: {html}")
    return html


def _host_port(endpoint: str | None) -> tuple[str, int] | None:
    """(host, port) of a ``tcp/HOST:PORT`` endpoint (already checked by `flags.endpoint`)."""
    if endpoint is None:
        return None
    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    return host.strip("[]"), int(port)


def _public(pool: CellPool) -> str:
    """The endpoint other hosts give `torc cell --connect` (HOST: this host's address)."""
    return pool.endpoint.replace("/127.0.0.1:", "/HOST:") if pool.router else pool.endpoint


def _reference_picks(scene: Scene) -> int | None:
    """The ORACLE's optimal pick count: from the scene file, else searched now."""
    if scene.provenance is not None and scene.provenance.oracle_picks > 0:
        return scene.provenance.oracle_picks
    return reference_pick_count(scene)


def add_bench_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc bench`."""
    parser.add_argument(
        "--policies", default="random,dg_select,oracle",
        help="comma-separated selection policies (default random,dg_select,oracle)",
    )  # fmt: skip
    parser.add_argument("--trials", type=int, default=10, help="trials per scene (default 10)")
    parser.add_argument("--limit", type=int, default=None, help="only the first N scenes")
    parser.add_argument(
        "--scenes", default=None,
        help="scene folder, glob or file (default data/scenes/clutter_*.json, the dataset)",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=Path, default=Path("out/bench"),
        help="results folder: episodes.jsonl, bench.json, report, plots (default out/bench)",
    )  # fmt: skip
    parser.add_argument(
        "--cells", type=int, default=os.cpu_count() or 1,
        help="cells side by side, each a full set of services (default: one per CPU core)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--max-picks", type=int, default=10, help="pick budget (default 10)")
    parser.add_argument(
        "--manifest", default=DEFAULT_MANIFEST,
        help=f"launch manifest of each cell (default {DEFAULT_MANIFEST})",
    )  # fmt: skip
    add_variation_args(
        parser, perturb_mm=BENCH_SHIFT_M * 1000.0, perturb_deg=BENCH_YAW_DEG,
        why="; trials of a scene must start from different states",
    )  # fmt: skip
    parser.add_argument(
        "--record", action="store_true",
        help="record each episode (every bus message) to DIR/recordings/"
        "<scene>-<policy>-t<trial>.mcap for `torc replay` (default: off)",
    )  # fmt: skip
    parser.add_argument(
        "--allow-code-change", action="store_true",
        help="resume a results folder that other code started (refused by default)",
    )  # fmt: skip
    where = parser.add_mutually_exclusive_group()
    where.add_argument(
        "--connect", type=flags.endpoint, default=None,
        help="join the router at tcp/HOST:PORT (e.g. `torc router`) instead of starting "
        "one; cells that other hosts start there with `torc cell --connect` run episodes "
        "too (default: a loopback router for this run's cells only)",
    )  # fmt: skip
    where.add_argument(
        "--listen", type=flags.endpoint, default=None,
        help="start the run's router on this endpoint, e.g. tcp/0.0.0.0:7447, so that other "
        "hosts' cells (`torc cell --connect tcp/THIS-HOST:7447`) join the run",
    )  # fmt: skip
    parser.add_argument(
        "--console-port", type=int, default=CONSOLE_PORT,
        help=f"port of the console for --policies human (default {CONSOLE_PORT})",
    )  # fmt: skip
    add_segmentation_arg(parser)
    add_secure_arg(parser)
    add_vlm_args(parser, with_defaults=False)


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmark; 0 when every episode is recorded and the report written."""
    policies = tuple(p.strip() for p in args.policies.split(",") if p.strip())
    try:
        if args.trials < 1 or args.cells < 0 or (args.limit is not None and args.limit < 1):
            raise ConfigError("--trials and --limit must be >= 1, --cells >= 0")
        if args.cells == 0 and args.connect is None and args.listen is None:
            raise ConfigError("--cells 0 needs --connect or --listen (cells of other hosts)")
        variation_configs(args)  # --perturb-mm, --perturb-deg: refused here, not in each cell
        # --vlm-*: given to every cell's gateway (bench_manifest keeps the gateway's args)
        manifest = with_vlm_flags(load_manifest(manifest_path(args.manifest)), vlm_flags(args))
        served = [s.name for s in manifest.services]
        unknown = [p for p in policies if K.policy_service(p) not in served]
        if not policies or unknown:
            available = [n.removeprefix("policy/") for n in served if n.startswith("policy/")]
            raise ConfigError(
                f"policies {unknown or list(policies)} are not in manifest {manifest.name!r}; "
                f"available: {', '.join(available)}"
            )
        plan = BenchPlan(
            policies=policies, trials=args.trials,
            scene_paths=tuple(find_scenes(args.scenes, args.limit)), out_dir=args.out,
            cells=args.cells, seed=args.seed, max_picks=args.max_picks,
            perturb_mm=args.perturb_mm, perturb_deg=args.perturb_deg,
            depth_noise=args.depth_noise, allow_code_change=args.allow_code_change,
            vlm_backend=args.vlm_backend or "none", vlm_model=args.vlm_model or "",
            record=args.record, connect=args.connect, listen=args.listen, secure=args.secure,
            console_port=args.console_port, segmentation=args.segmentation,
            grounding=args.grounding,
        )  # fmt: skip
        plan.perception_flags  # noqa: B018 -- refuses --grounding vlm with gt, here once
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with stop_on_signals() as stop:
        try:
            run_bench(plan, manifest, stop)
        except TorcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    if stop.is_set():
        print(f"[bench] interrupted; rerun the same command to resume ({plan.jsonl})")
        return 130
    return 0
