"""Several cells side by side on one router, each a full set of service processes.

A cell is one namespace with its own simulator, perception, grasp, motion, policies and
executive, so episodes in different cells never share state. The pool starts its own cells
(``<prefix>-<k>``) and, given a router to join and an `admit` test, also uses the cells other
hosts announce there (`torc cell`, `services.bench.announce`), as they come and go.
`CellPool.run` hands episode jobs to whichever cell is free; a cell whose episode call fails
(a service crashed or timed out, the host went away) waits for its services to come back
before it takes the next job; a host's cell that does not come back leaves the pool.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import RequestTimeout, TorcError
from protocol.router import Router
from services.bench.announce import CellInfo
from services.launch.demo import free_port
from services.launch.manifest import Manifest
from services.launch.status import live_services
from services.launch.supervisor import Supervisor
from services.planner.config import Timeouts
from services.record.sink import RecordTopic, info_of
from services.sim.service import SCENE_DIR
from services.sim.variation import with_sim_flags

EPISODE_TIMEOUT_S = 1800.0  # an episode of a policy that answers by itself [s]
HOST_LOST_S = 60.0  # a host's cell unreachable this long mid-episode: run the job elsewhere [s]
DISCOVER_S = 3.0  # how often the pool looks for cells announced by other hosts [s]
POLL_S = 1.0  # how often a host's cell is checked while it comes back [s]
HOST_BACK_S = 120.0  # a host's failed cell not back with all its services by then leaves [s]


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


Admit = Callable[[CellInfo], str]  # why a run must not use an announced cell ("" = use it)
Log = Callable[[str], None]


@dataclass
class Cell:
    """One cell the pool runs episodes on.

    Attributes:
        ns: its namespace.
        host: "" for the pool's own cells; the announcing host's name otherwise.
        supervisor: the pool's own cells' process supervisor (None for a host's cell).
        info: what a host's cell announced (None for the pool's own).
    """

    ns: str
    host: str = ""
    supervisor: Supervisor | None = None
    info: CellInfo | None = None


class CellPool:
    """`n_cells` cells of `manifest` on one router, plus the cells other hosts announce.

    Args:
        n_cells: cells to start here (0 only with `connect` and `admit`).
        manifest: the services of each cell.
        log_dir: service logs go to ``<log_dir>/<ns>/<instance>.log``.
        prefix: namespace prefix.
        ready_timeout_s: how long the services of all cells may take to come up [s].
        record_dir: record every episode to ``<record_dir>/<episode_id>.mcap``
            (`services.record`); None: no recordings.
        connect: the router to join; None: start one in this process.
        listen: (host, port) the router started here listens on; None: a free loopback port.
        secure: a host folder of ``torc secure init`` (every process here logs in with it).
        admit: also use the cells hosts announce on the router (`torc cell`) that this
            test accepts; None: only the pool's own.
        log: where the pool says which cells join and leave.
    """

    def __init__(
        self,
        n_cells: int,
        manifest: Manifest,
        log_dir: Path,
        prefix: str = "bench",
        ready_timeout_s: float = 240.0,
        record_dir: Path | None = None,
        connect: str | None = None,
        listen: tuple[str, int] | None = None,
        secure: str | None = None,
        admit: Admit | None = None,
        log: Log = print,
    ) -> None:
        if n_cells < 0 or (n_cells == 0 and admit is None):
            raise ValueError(f"n_cells must be >= 1 (or 0 with hosts' cells), got {n_cells}")
        if connect is not None and listen is not None:
            raise ValueError("give connect (a router to join) or listen (start one), not both")
        self.listen = listen
        self.cells = [Cell(f"{prefix}-{k}") for k in range(n_cells)]
        self.manifest = manifest
        self.log_dir = log_dir
        self.ready_timeout_s = ready_timeout_s
        self.record_dir = record_dir
        self.connect, self.secure, self.admit, self.log = connect, secure, admit, log
        self.endpoint = connect or ""  # the router everything here uses (set on entering)
        self._records: RecordTopic | None = None
        self._refused: set[tuple[str, str]] = set()  # (ns, instance) of cells not admitted
        self.router: Router | None = None
        self.bus: Bus | None = None
        self._threads: list[threading.Thread] = []

    @property
    def namespaces(self) -> list[str]:
        return [c.ns for c in self.cells]

    @property
    def supervisors(self) -> list[Supervisor]:
        return [c.supervisor for c in self.cells if c.supervisor is not None]

    def __enter__(self) -> CellPool:
        try:
            if self.connect is None:
                host, port = self.listen or ("127.0.0.1", free_port())
                self.router = Router(port, host, secure=self.secure)
                endpoint = self.router.endpoint.replace("/0.0.0.0:", "/127.0.0.1:")
            else:
                endpoint = self.connect
            self.endpoint = endpoint
            for cell in self.cells:
                cell.supervisor = Supervisor(
                    self.manifest, endpoint, cell.ns, self.log_dir / cell.ns, secure=self.secure
                )
                cell.supervisor.start()
            for sup in self.supervisors:
                sup.wait_ready(self.ready_timeout_s)
            self.bus = Bus.connect(endpoint, "bench", secure=self.secure)
            if self.record_dir is not None:
                self._records = RecordTopic(self.bus, self.namespaces)
            if not self.cells:
                self._wait_for_a_host()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self, join_s: float = 60.0) -> None:
        """Stop every service of the pool's own cells, then the router; wait for the cell
        threads (an interrupted run leaves them finishing a call or a job's preparation).
        Hosts' cells keep running for the next run."""
        bus, self.bus = self.bus, None
        if bus is not None:
            bus.close()
        for sup in self.supervisors:
            sup.stop()
        for cell in self.cells:
            cell.supervisor = None
        for t in self._threads:
            t.join(join_s)
        self._threads = []
        if self.router is not None:
            self.router.close()
            self.router = None

    def health(self, service: str, timeout_s: float = 10.0) -> m.HealthReply:
        """Health of `service` in the first cell."""
        assert self.bus is not None, "use CellPool as a context manager"
        key = K.Keys(self.cells[0].ns).endpoint(service, K.HEALTH)
        return self.bus.call(key, m.HealthRequest(), m.HealthReply, timeout_s)

    # ------------------------------------------------------------ hosts' cells

    def discover(self) -> list[Cell]:
        """Admit the cells announced since the last look; the new ones (also in `cells`)."""
        if self.admit is None or self.bus is None:
            return []
        known = {c.ns for c in self.cells}
        new = []
        for ns, service, instance in live_services(self.bus):
            if service != K.CELL or ns in known or (ns, instance) in self._refused:
                continue
            try:
                key = K.Keys(ns).endpoint(K.CELL, K.HEALTH)
                reply = self.bus.call(key, m.HealthRequest(), m.HealthReply, 5.0)
                info = CellInfo.from_detail(reply.detail)
            except TorcError as exc:
                self.log(f"[bench] not using cell {ns}: its announcement: {exc}")
                self._refused.add((ns, instance))
                continue
            why = self.admit(info)
            if why:
                self.log(f"[bench] not using cell {ns} on {info.host}: {why}")
                self._refused.add((ns, instance))
                continue
            cell = Cell(ns, info.host, info=info)
            self.cells.append(cell)
            known.add(ns)
            if self._records is not None:
                self._records.follow(ns)
            self.log(f"[bench] cell {ns} on {info.host} joins")
            new.append(cell)
        return new

    def _wait_for_a_host(self) -> None:
        deadline = time.monotonic() + self.ready_timeout_s
        self.log(f"[bench] waiting up to {self.ready_timeout_s:.0f} s for a cell (`torc cell`)")
        while not self.discover():
            if time.monotonic() > deadline:
                raise RequestTimeout(
                    f"no usable cell announced itself on {self.endpoint} within "
                    f"{self.ready_timeout_s:.0f} s: start some with `torc cell --connect "
                    "ROUTER`, or give --cells N to start them here"
                )
            time.sleep(POLL_S)

    def _host_ready(self, cell: Cell, timeout_s: float, cancel: threading.Event) -> bool:
        """Wait until a host's cell announces itself with all its services alive again;
        False when it did not within `timeout_s` (or `cancel` was set)."""
        assert cell.info is not None and self.bus is not None
        want = {K.CELL, *cell.info.services}
        deadline = time.monotonic() + timeout_s
        while not cancel.is_set():
            live = {s for ns, s, _ in live_services(self.bus, cell.ns) if ns == cell.ns}
            if want <= live:
                return True
            if time.monotonic() > deadline:
                return False
            cancel.wait(POLL_S)
        return False

    # ------------------------------------------------------------ running

    def run(self, jobs: Iterable[EpisodeJob], on_done: Done, stop: threading.Event) -> None:
        """Run every job on the first free cell; returns when all are done or `stop` is set.

        `jobs` is read lazily, one job at a time by whichever cell is free, so it may be a
        generator that does work per job. `on_done(job, result, error, ns)` is called (one
        call at a time) with the result, or with None and the error text when the episode
        call failed; when it returns True the job is queued again (a retry). Cells that
        hosts announce meanwhile join; a host's cell that fails and does not come back
        within the ready timeout leaves (its job, if retried, goes to another cell).
        """
        todo = iter(jobs)
        over = threading.Event()  # set when the run ends: cells waiting to come back give up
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

        def work(cell: Cell) -> None:
            try:
                while (job := take()) is not None:
                    result, error = self._episode(cell, job)
                    if stop.is_set():
                        return  # the run was cut short: the episode counts as not done
                    with cond:
                        state["in_flight"] -= 1
                        if on_done(job, result, error, cell.ns):
                            retries.append(job)
                        cond.notify_all()
                    if not error:
                        continue
                    if cell.supervisor is not None:
                        cell.supervisor.wait_ready(self.ready_timeout_s, cancel=over)
                    elif not self._host_ready(cell, HOST_BACK_S, over):
                        with cond:
                            self.cells.remove(cell)
                        if not over.is_set():  # not back in time (else: the run ended)
                            self.log(f"[bench] cell {cell.ns} on {cell.host} left the run")
                        return
            except BaseException as exc:  # a job generator or callback bug: end the run
                crashed.append(exc)

        def start(cell: Cell) -> None:
            t = threading.Thread(target=work, args=(cell,), name=f"cell-{cell.ns}", daemon=True)
            self._threads.append(t)
            t.start()

        for cell in list(self.cells):
            start(cell)
        next_look = time.monotonic() + DISCOVER_S
        try:
            while not crashed:
                with cond:
                    finished = state["exhausted"] and state["in_flight"] == 0 and not retries
                alive = any(t.is_alive() for t in self._threads)
                if finished or (self.admit is None and not alive) or stop.wait(0.2):
                    break
                if self.admit is not None and time.monotonic() >= next_look:
                    for cell in self.discover():
                        start(cell)
                    next_look = time.monotonic() + DISCOVER_S
        finally:
            over.set()
        if crashed:
            raise crashed[0]

    def _episode(self, cell: Cell, job: EpisodeJob) -> tuple[m.EpisodeResult | None, str]:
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
        key = K.Keys(cell.ns).endpoint(K.PLANNER, K.PLANNER_RUN)
        timeout_s = episode_timeout_s(job)
        wait = None if cell.supervisor is not None else HOST_LOST_S  # a host may not return

        def call() -> m.EpisodeResult:
            return bus.call(key, request, m.EpisodeResult, timeout_s, route_wait_s=wait)

        try:
            if self._records is None or self.record_dir is None:
                return call(), ""
            path = self.record_dir / f"{job.episode_id}.mcap"
            with self._records.recording(job.episode_id, path, info_of(request, cell.ns)) as file:
                result = call()
                file.wait_last()
            return result, ""
        except TorcError as exc:
            return None, f"{type(exc).__name__}: {exc}"
