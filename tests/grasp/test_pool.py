"""PlannerPool: the same answers as one process, and a dead worker is an error, not a hang."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ConfigError, InvalidRequest, TorcError
from protocol.router import Router
from services.grasp.planner import GraspPlanner, GraspPlannerConfig
from services.grasp.pool import PlannerPool, shares_of
from services.grasp.service import GraspService
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import Supervisor
from tests.conftest import free_port
from tests.grasp.conftest import box_cloud
from tests.grasp.test_service_validation import _segment
from tests.protocol.samples import scene_state


@pytest.fixture(scope="module")
def pool():
    pool = PlannerPool(GraspPlannerConfig(), processes=2)
    yield pool
    pool.close()


def _same(a, b) -> None:
    assert sorted(a) == sorted(b)
    for oid in a:
        assert a[oid].status_counts == b[oid].status_counts
        assert a[oid].blocked_by == b[oid].blocked_by
        assert a[oid].blocker_sets == b[oid].blocker_sets
        assert len(a[oid].valid) == len(b[oid].valid)
        for ga, gb in zip(a[oid].valid, b[oid].valid, strict=True):
            np.testing.assert_array_equal(ga.T_world_hand, gb.T_world_hand)
            np.testing.assert_array_equal(ga.q_grasp_rad, gb.q_grasp_rad)
            np.testing.assert_array_equal(ga.q_pregrasp_rad, gb.q_pregrasp_rad)


def test_pool_answers_as_one_process(pool, robot, boxed_in, make_scene) -> None:
    """Boxed-in (blocked) and free objects: every field the same as one planner gives."""
    one = GraspPlanner(GraspPlannerConfig(), robot)
    points, normals = boxed_in
    _same(pool.plan(points, normals, 0.0, seed=4), one.plan(points, normals, 0.0, seed=4))
    points, normals = make_scene(
        [((0.05, 0.05, 0.10), (0.5, 0.0, 0.05)), ((0.04, 0.04, 0.06), (0.45, 0.2, 0.03))]
    )
    _same(pool.plan(points, normals, 0.0, seed=1), one.plan(points, normals, 0.0, seed=1))


def test_bad_input_is_refused_with_its_evidence(pool) -> None:
    with pytest.raises(InvalidRequest) as info:
        pool.plan({1: np.zeros((5, 3))}, {1: np.zeros((4, 3))}, 0.0, seed=0)
    assert info.value.evidence["object_id"] == 1


def test_a_dead_worker_is_an_error_and_the_next_request_works(pool, make_scene) -> None:
    points, normals = make_scene([((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))])
    os.kill(pool.worker_pids()[0], signal.SIGKILL)
    with pytest.raises(TorcError, match="worker process died"):
        pool.plan(points, normals, 0.0, seed=0)
    assert len(pool.plan(points, normals, 0.0, seed=0)[1].valid) == 10


def test_shares_deal_large_objects_first_and_drop_empty_shares() -> None:
    points = {oid: np.zeros((n, 3)) for oid, n in {1: 10, 2: 300, 3: 50, 4: 200}.items()}
    assert shares_of(points, 2) == [[2, 3], [4, 1]]
    assert shares_of(points, 6) == [[2], [4], [3], [1]]


def test_one_process_needs_no_pool() -> None:
    with pytest.raises(ConfigError):
        PlannerPool(GraspPlannerConfig(), processes=1)


def test_the_service_with_two_processes_answers_over_the_bus_as_in_process(tmp_path) -> None:
    """`python -m services.grasp --processes 2`, its own process on the bus: health names
    the processes, and the plan equals the in-process service's."""
    box = _segment(1, *box_cloud((0.04, 0.04, 0.06), (0.55, 0.0, 0.03), n=400))
    other = _segment(2, *box_cloud((0.04, 0.04, 0.06), (0.55, 0.05, 0.03), n=400))
    scene = dataclasses.replace(scene_state(), objects=[box, other], occlusion=None)
    request = codec.decode(
        codec.encode(m.GraspRequest(scene=scene, table_z_m=0.0, seed=7)), m.GraspRequest
    )
    router = Router(free_port())
    spec = ServiceSpec(K.GRASP, "services.grasp", args=("--processes", "2"))
    sup = Supervisor(Manifest(services=(spec,), name="pool"), router.endpoint, "pool", tmp_path)
    try:
        sup.start()
        sup.wait_ready(120.0)
        bus = Bus.connect(router.endpoint, "pooltest")
        keys = K.Keys("pool")
        health = bus.call(keys.endpoint(K.GRASP, K.HEALTH), m.HealthRequest(), m.HealthReply, 10)
        assert health.detail["processes"] == "2"
        reply = bus.call(keys.endpoint(K.GRASP, K.GRASP_PLAN), request, m.GraspPlan, 60.0)
        bus.close()
    finally:
        sup.stop()
        router.close()
    local = GraspService().plan(request)
    assert [o.object_id for o in reply.objects] == [1, 2]
    for got, want in zip(reply.objects, local.objects, strict=True):
        assert got.rejected == want.rejected and got.blocked_by == want.blocked_by
        assert [g.score for g in got.grasps] == [g.score for g in want.grasps]
        for g, w in zip(got.grasps, want.grasps, strict=True):
            np.testing.assert_array_equal(g.q_rad, w.q_rad)


def _children(pid: int) -> list[int]:
    """Processes whose parent is `pid` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(entry))
            except (OSError, IndexError, ValueError):
                continue
    return out


def _running(pid: int) -> bool:
    """Whether `pid` exists and is not a zombie waiting for its new parent to reap it."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_workers_end_when_their_service_is_killed() -> None:
    """SIGKILL runs no cleanup in the service: its worker processes still end on their own."""
    router = Router(free_port())
    service = subprocess.Popen(
        [sys.executable, "-m", "services.grasp", "--connect", router.endpoint, "--ns", "orphan",
         "--processes", "2"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        while len(children := _children(service.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(children) >= 2, "the workers did not start"
        service.kill()
        service.wait(10.0)
        deadline = time.monotonic() + 10.0
        while any(_running(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [c for c in children if _running(c)]
        assert not left, f"worker processes {left} outlived their service"
    finally:
        service.kill()
        router.close()
