"""Several cells side by side on one router, each a full set of service processes.

A cell is one namespace (``<prefix>-<k>``) with its own simulator, perception, grasp, motion,
policies and executive, so episodes in different cells never share state. `CellPool.run`
hands episode jobs to whichever cell is free; a cell whose episode call fails (a service
crashed or timed out) waits for its supervisor to bring the services back before it takes
the next job.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import TorcError
from protocol.router import Router
from services.launch.demo import free_port
from services.launch.manifest import Manifest
from services.launch.supervisor import Supervisor
from services.planner.config import Timeouts
from services.record.sink import RecordTopic, info_of
from services.sim.service import SCENE_DIR
from services.sim.variation import with_sim_flags

EPISODE_TIMEOUT_S = 1800.0  # an episode of a policy that answers by itself [s]


def episode_timeout_s(job: EpisodeJob) -> float:
    """How long the bench waits for `job`'s episode [s]: a HUMAN episode also gets the
    person's longest answer time at every pick, so a slow expert is never cut off."""
    if job.policy != K.HUMAN:
        return EPISODE_TIMEOUT_S
    return EPISODE_TIMEOUT_S + job.max_picks * Timeouts().human_select_s


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to run.

    Attributes:
        scene: scene name (for records).
        scene_path: the scene file the simulator loads; its folder must be the cells'
            scene folder (`bench_manifest`), as the episode names the scene by its stem.
        policy: selection policy.
        trial: trial index on this scene.
        seed: episode seed.
        max_picks: pick budget.
    """

    scene: str
    scene_path: Path
    policy: str
    trial: int
    seed: int
    max_picks: int

    @property
    def episode_id(self) -> str:
        return f"{self.scene}-{self.policy}-t{self.trial}"


Done = Callable[[EpisodeJob, m.EpisodeResult | None, str, str], bool]


def bench_manifest(
    manifest: Manifest, sim_flags: tuple[str, ...] = (), scene_dir: Path | None = None
) -> Manifest:
    """`manifest` with the executive's step snapshots off (benchmarks need no pictures) and
    `sim_flags` (`services.sim.variation.sim_flags`: perturbation, depth noise) given to
    its simulator.

    With `scene_dir`, the simulator looks scene names up there (a reset takes names, not
    paths) and starts on the committed demo scene until the first episode's reset.
    """
    services = tuple(
        dataclasses.replace(s, args=(*s.args, "--no-snapshots")) if s.name == K.PLANNER else s
        for s in manifest.services
    )
    scene_flags: tuple[str, ...] = ()
    if scene_dir is not None:
        boot = str(SCENE_DIR / "demo.json")
        scene_flags = ("--scene-dir", str(scene_dir.resolve()), "--scene", boot)
    manifest = dataclasses.replace(manifest, services=services)
    return with_sim_flags(manifest, (*scene_flags, *sim_flags))


class CellPool:
    """`n_cells` cells of `manifest` on one in-process router.

    Args:
        n_cells: cells to start.
        manifest: the services of each cell.
        log_dir: service logs go to ``<log_dir>/<ns>/<instance>.log``.
        prefix: namespace prefix.
        ready_timeout_s: how long the services of all cells may take to come up [s].
        record_dir: record every episode to ``<record_dir>/<episode_id>.mcap``
            (`services.record`); None: no recordings.
    """

    def __init__(
        self,
        n_cells: int,
        manifest: Manifest,
        log_dir: Path,
        prefix: str = "bench",
        ready_timeout_s: float = 240.0,
        record_dir: Path | None = None,
    ) -> None:
        if n_cells < 1:
            raise ValueError(f"n_cells must be >= 1, got {n_cells}")
        self.namespaces = [f"{prefix}-{k}" for k in range(n_cells)]
        self.manifest = manifest
        self.log_dir = log_dir
        self.ready_timeout_s = ready_timeout_s
        self.record_dir = record_dir
        self._records: RecordTopic | None = None
        self.router: Router | None = None
        self.bus: Bus | None = None
        self.supervisors: list[Supervisor] = []
        self._threads: list[threading.Thread] = []

    def __enter__(self) -> CellPool:
        self.router = Router(free_port())
        try:
            for ns in self.namespaces:
                sup = Supervisor(self.manifest, self.router.endpoint, ns, self.log_dir / ns)
                self.supervisors.append(sup)
                sup.start()
            for sup in self.supervisors:
                sup.wait_ready(self.ready_timeout_s)
            self.bus = Bus.connect(self.router.endpoint, "bench")
            if self.record_dir is not None:
                self._records = RecordTopic(self.bus, self.namespaces)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self, join_s: float = 60.0) -> None:
        """Stop every service of every cell, then the router; wait for the cell threads
        (an interrupted run leaves them finishing a call or a job's preparation)."""
        bus, self.bus = self.bus, None
        if bus is not None:
            bus.close()
        for sup in self.supervisors:
            sup.stop()
        self.supervisors = []
        for t in self._threads:
            t.join(join_s)
        self._threads = []
        if self.router is not None:
            self.router.close()
            self.router = None

    def health(self, service: str, timeout_s: float = 10.0) -> m.HealthReply:
        """Health of `service` in the first cell."""
        assert self.bus is not None, "use CellPool as a context manager"
        key = K.Keys(self.namespaces[0]).endpoint(service, K.HEALTH)
        return self.bus.call(key, m.HealthRequest(), m.HealthReply, timeout_s)

    def run(self, jobs: Iterable[EpisodeJob], on_done: Done, stop: threading.Event) -> None:
        """Run every job on the first free cell; returns when all are done or `stop` is set.

        `jobs` is read lazily, one job at a time by whichever cell is free, so it may be a
        generator that does work per job. `on_done(job, result, error, ns)` is called (one
        call at a time) with the result, or with None and the error text when the episode
        call failed; when it returns True the job is queued again (a retry).
        """
        todo = iter(jobs)
        retries: deque[EpisodeJob] = deque()
        cond = threading.Condition()
        state = {"in_flight": 0, "exhausted": False}
        crashed: list[BaseException] = []

        def take() -> EpisodeJob | None:
            with cond:
                while not (stop.is_set() or crashed):
                    job: EpisodeJob | None
                    if retries:
                        job = retries.popleft()
                    elif not state["exhausted"]:
                        job = next(todo, None)
                        state["exhausted"] = job is None
                    else:
                        job = None
                    if job is not None:
                        state["in_flight"] += 1
                        return job
                    if state["in_flight"] == 0:
                        return None  # nothing left, and nothing running that could retry
                    cond.wait(0.2)
                return None

        def work(ns: str, sup: Supervisor) -> None:
            try:
                while (job := take()) is not None:
                    result, error = self._episode(ns, job)
                    if stop.is_set():
                        return  # the run was cut short: the episode counts as not done
                    with cond:
                        state["in_flight"] -= 1
                        if on_done(job, result, error, ns):
                            retries.append(job)
                        cond.notify_all()
                    if error:
                        sup.wait_ready(self.ready_timeout_s, cancel=stop)
            except BaseException as exc:  # a job generator or callback bug: end the run
                crashed.append(exc)

        threads = [
            threading.Thread(target=work, args=(ns, sup), name=f"cell-{ns}", daemon=True)
            for ns, sup in zip(self.namespaces, self.supervisors, strict=True)
        ]
        self._threads = threads
        for t in threads:
            t.start()
        while any(t.is_alive() for t in threads) and not crashed:
            if stop.wait(0.2):
                return
        if crashed:
            raise crashed[0]

    def _episode(self, ns: str, job: EpisodeJob) -> tuple[m.EpisodeResult | None, str]:
        bus = self.bus
        if bus is None:
            return None, "the cell pool is closed"
        request = m.EpisodeRequest(
            scene=job.scene_path.stem,  # a name in the cells' --scene-dir
            policy=job.policy,
            seed=job.seed,
            max_picks=job.max_picks,
            episode_id=job.episode_id,
            record=self._records is not None,
        )
        key = K.Keys(ns).endpoint(K.PLANNER, K.PLANNER_RUN)
        try:
            if self._records is None or self.record_dir is None:
                return bus.call(key, request, m.EpisodeResult, episode_timeout_s(job)), ""
            path = self.record_dir / f"{job.episode_id}.mcap"
            with self._records.recording(job.episode_id, path, info_of(request, ns)) as file:
                result = bus.call(key, request, m.EpisodeResult, episode_timeout_s(job))
                file.wait_last()
            return result, ""
        except TorcError as exc:
            return None, f"{type(exc).__name__}: {exc}"
