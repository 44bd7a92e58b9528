"""Grasp planning of one scene spread over worker processes, a share of the objects each.

`GraspPlanner.plan` plans every object on its own (its own random stream, its own IK seeds;
the other objects are only obstacles), so a worker planning some objects with `only=` gives
each of them exactly the answer one process planning all of them gives. The workers start
once, each with its own robot model; a request sends each share the scene (about 0.5 MB pickled
for a cluttered scene) and the worker builds its validator from it (about 13 ms).

Shares: objects sorted by point count, dealt round-robin into one share per worker. Each
share builds its own validator, so more shares than workers cost more than they balance
(measured on recorded requests: `benchmarks.replay_requests DIR --processes 2`). An
object's cost varies far more than its points do, so the gain is below N-fold: the
slowest share sets the time.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from protocol.errors import ConfigError, TorcError
from protocol.messages.volume import OcclusionVolume
from services.grasp.planner import GraspPlanner, GraspPlannerConfig, ObjectGrasps, check_inputs

_planner: GraspPlanner | None = None  # a worker process's own planner
_PARENT_POLL_S = 0.5  # how often a worker checks that its service still runs [s]


def _start_worker(config: GraspPlannerConfig, service_pid: int) -> None:
    global _planner
    _planner = GraspPlanner(config)
    threading.Thread(target=_exit_with, args=(service_pid,), daemon=True).start()


def _exit_with(service_pid: int) -> None:
    """End this worker once the service that started it is gone (even by SIGKILL, which
    runs no cleanup there): a worker never outlives its service."""
    while os.getppid() == service_pid:
        time.sleep(_PARENT_POLL_S)
    os._exit(0)


def _ready() -> bool:
    return _planner is not None


def _plan_share(
    points: dict[int, np.ndarray],
    normals: dict[int, np.ndarray],
    table_z: float,
    seed: int,
    share: list[int],
    occlusion: OcclusionVolume | None,
) -> dict[int, ObjectGrasps]:
    assert _planner is not None, "worker started without its planner"
    return _planner.plan(points, normals, table_z, seed, only=share, occlusion=occlusion)


def shares_of(points: dict[int, np.ndarray], n_shares: int) -> list[list[int]]:
    """Object ids dealt round-robin by point count (largest first) into up to `n_shares`
    non-empty shares."""
    ranked = sorted(points, key=lambda oid: (-len(points[oid]), oid))
    shares = [ranked[i::n_shares] for i in range(n_shares)]
    return [s for s in shares if s]


class PlannerPool:
    """`GraspPlanner.plan` over `processes` worker processes.

    Args:
        config: the planner configuration every worker uses.
        processes: worker processes (>= 2; one process needs no pool).
    """

    def __init__(self, config: GraspPlannerConfig, processes: int) -> None:
        if processes < 2:
            raise ConfigError("a planner pool needs at least 2 processes", got=processes)
        self.config = config
        self.processes = processes
        self._executor = self._start()

    def _start(self) -> ProcessPoolExecutor:
        # spawn: fresh interpreters, children of this process (never a fork of its threads,
        # and no fork server left behind if this process is killed).
        context = multiprocessing.get_context("spawn")
        executor = ProcessPoolExecutor(
            self.processes,
            mp_context=context,
            initializer=_start_worker,
            initargs=(self.config, os.getpid()),
        )
        # Start every worker and load its robot model now, not in the first request.
        try:
            for ready in [executor.submit(_ready) for _ in range(self.processes)]:
                ready.result()
        except BrokenProcessPool as exc:
            executor.shutdown(wait=False, cancel_futures=True)
            raise TorcError(
                "the grasp planning worker processes could not start (their planner failed "
                "to load; run with --processes 1 to see why)",
                processes=self.processes,
            ) from exc
        return executor

    def plan(
        self,
        points_by_id: dict[int, np.ndarray],
        normals_by_id: dict[int, np.ndarray],
        table_z: float,
        seed: int,
        occlusion: OcclusionVolume | None = None,
    ) -> dict[int, ObjectGrasps]:
        """What `GraspPlanner.plan` returns for every object, planned across the workers.

        Raises:
            TorcError: a worker died (the pool is restarted for the next request), or the
                planner's own errors (e.g. `InvalidRequest`).
        """
        check_inputs(points_by_id, normals_by_id)  # here, with its evidence, not in a worker
        shares = shares_of(points_by_id, self.processes)
        out: dict[int, ObjectGrasps] = {}
        try:
            futures: list[Future[dict[int, ObjectGrasps]]] = [
                self._executor.submit(
                    _plan_share, points_by_id, normals_by_id, table_z, seed, share, occlusion
                )
                for share in shares
            ]
            for future in futures:
                out.update(future.result())
        except BrokenProcessPool as exc:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = self._start()
            raise TorcError(
                "a grasp planning worker process died; the pool was restarted",
                processes=self.processes,
            ) from exc
        return {oid: out[oid] for oid in sorted(out)}

    def worker_pids(self) -> list[int]:
        """The worker processes' ids (for health checks and tests)."""
        return sorted(self._executor._processes)  # no public accessor in concurrent.futures

    def close(self) -> None:
        """Stop the workers."""
        self._executor.shutdown(wait=True, cancel_futures=True)
