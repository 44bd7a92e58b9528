"""Two hosts for real: a secured cell split over a veth link, an episode, a 5 s link outage.

The robot PC's namespace runs ``torc up`` of deploy/robot_pc.toml with its in-process
router (mutual TLS, logins, access control from ``torc secure init``); the GPU server's
namespace runs ``torc up --connect`` of deploy/gpu_server.toml. An episode runs on the
robot PC with its perception on the GPU server; after its first step the link goes down
for 5 s. The episode must end in time, either with the target picked or with a failure
that names its reason, and a second episode must run on the recovered cell. Needs root
and ``ip netns`` (skipped with the reason otherwise); the namespaces, the link and the
addresses are created here and deleted after, also on failure.
"""

from __future__ import annotations

import re
import subprocess
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import pytest

from protocol.keys import CONSOLE
from protocol.messages.planner import EndReason
from services.launch.cli import main
from services.launch.supervisor import REPO_ROOT
from tests.security.netns import Link, netns_reason, run_in, start_in, stop, wait_for

pytestmark = pytest.mark.slow
PORT = 7447  # the router's port; free in a namespace made here
ROBOT_MANIFEST, GPU_MANIFEST = "deploy/robot_pc.toml", "deploy/gpu_server.toml"
ROUTER_UP_S = 60.0  # torc up's in-process router listening [s]
CELL_UP_S = 240.0  # every service of both halves up, on a loaded 2-core machine [s]
HEALTHY_S = 30.0  # then every one answering health in `torc status` [s]
OUTAGE_S = 5.0  # the link is down this long [s]
FIRST_STEP_S = 120.0  # the episode's first step line [s]
EPISODE_END_S = 150.0  # after the outage: far below any hang (the planner call waits 1800 s)
SECOND_EPISODE_S = 150.0  # the whole second episode [s]
STEP = re.compile(r"^step \d+: ", re.M)
SUMMARY = re.compile(r"^\[episode\] (SUCCESS|FAILURE): (\w+) \((.+)\); picks \d+", re.M)
REASONS = set(get_args(EndReason))


@dataclass(frozen=True)
class Cell:
    """The split cell, up.

    Attributes:
        link: the two namespaces and the veth pair between them.
        folder: the robot PC's host folder of ``torc secure init``.
        router: the router's TLS endpoint on the robot PC.
        logs: folder of every log of this module.
    """

    link: Link
    folder: Path
    router: str
    logs: Path


def _services(manifest: str) -> set[str]:
    """Names of the services `manifest` runs under ``torc up --no-console``."""
    doc = tomllib.loads((REPO_ROOT / manifest).read_text())
    return {s["name"] for s in doc["service"]} - {CONSOLE}


def _status(cell: Cell) -> subprocess.CompletedProcess:
    return run_in(
        cell.link.robot,
        ["services.launch.cli", "status", "--connect", cell.router, "--timeout", "3",
         "--secure", str(cell.folder)],
        timeout_s=60.0,
    )  # fmt: skip


def _healthy(cell: Cell, want: set[str]) -> tuple[set[str], str]:
    """Services `torc status` lists with a health reply, and its whole output; asks again
    for up to `HEALTHY_S` until that is every service of `want`."""
    deadline = time.monotonic() + HEALTHY_S
    while True:
        done = _status(cell)
        rows = [line.split() for line in done.stdout.splitlines()[1:]]
        good = {row[1] for row in rows if len(row) > 2 and "error:" not in row}
        if good >= want or time.monotonic() > deadline:
            return good, done.stdout + done.stderr
        time.sleep(1.0)


def _episode(cell: Cell, log: Path, max_picks: int) -> subprocess.Popen:
    return start_in(
        cell.link.robot,
        ["services.launch.cli", "episode", "--secure", str(cell.folder), "--connect",
         cell.router, "--scene", "demo", "--policy", "random", "--max-picks", str(max_picks)],
        log,
    )  # fmt: skip


def _wait(proc: subprocess.Popen, timeout_s: float, log: Path) -> int:
    """`proc`'s exit code; fails the test, with its log, when it runs past `timeout_s`."""
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the episode hung: still running after {timeout_s:g} s\n{log.read_text()}")


def _ended_with_reason(rc: int, out: str) -> tuple[str, str]:
    """(status, reason) of an episode's summary; asserts exit code and summary agree."""
    found = SUMMARY.search(out)
    assert found is not None, f"no summary line (exit {rc}):\n{out}"
    status, reason, detail = found.groups()
    assert reason in REASONS and detail.strip(), out
    if status == "SUCCESS":
        assert rc == 0 and reason == "target_picked", out
        steps = [line for line in out.splitlines() if STEP.match(line)]
        assert steps and " picked_target;" in steps[-1], out  # the sim's outcome of the pick
    else:
        assert rc == 1 and reason != "target_picked", out
    return status, reason


@pytest.fixture(scope="module")
def cell(tmp_path_factory) -> Iterator[Cell]:
    """Both halves up in their namespaces, every service healthy in `torc status`."""
    reason = netns_reason()
    if reason:
        pytest.skip(reason)
    link = Link.of("e", 214)
    root = tmp_path_factory.mktemp("twohost-episode")
    hosts = f"robot-pc={link.robot_ip},gpu-server={link.gpu_ip}"
    code = main(["secure", "init", str(root / "secure"), "--hosts", hosts,
                 "--manifest", f"robot-pc={ROBOT_MANIFEST}",
                 "--manifest", f"gpu-server={GPU_MANIFEST}"])  # fmt: skip
    assert code == 0
    router = f"tls/{link.robot_ip}:{PORT}"
    gl = {"MUJOCO_GL": "egl"}
    procs: list[subprocess.Popen] = []
    try:
        link.make()
        robot_log, gpu_log = root / "robot-pc.log", root / "gpu-server.log"
        procs.append(start_in(link.robot, [
            "services.launch.cli", "up", "--secure", str(root / "secure" / "robot-pc"),
            "--host", link.robot_ip, "--port", str(PORT), "--manifest", ROBOT_MANIFEST,
            "--no-console", "--log-dir", str(root / "robot-logs"),
            "--ready-timeout", str(CELL_UP_S),
        ], robot_log, gl))  # fmt: skip
        wait_for(procs[0], robot_log, "router listening on", ROUTER_UP_S)
        procs.append(start_in(link.gpu, [
            "services.launch.cli", "up", "--secure", str(root / "secure" / "gpu-server"),
            "--connect", router, "--manifest", GPU_MANIFEST,
            "--log-dir", str(root / "gpu-logs"), "--ready-timeout", str(CELL_UP_S),
        ], gpu_log, gl))  # fmt: skip
        t0 = time.monotonic()
        wait_for(procs[1], gpu_log, "all services up", CELL_UP_S)
        wait_for(procs[0], robot_log, "all services up", CELL_UP_S - (time.monotonic() - t0))
        up = Cell(link, root / "secure" / "robot-pc", router, root)
        want = _services(ROBOT_MANIFEST) | _services(GPU_MANIFEST)
        good, out = _healthy(up, want)
        assert good == want, f"not healthy: {sorted(want - good)}\n{out}"
        yield up
    finally:
        stop(procs)
        link.delete()


def test_an_episode_across_the_link_survives_an_outage_and_the_cell_recovers(cell):
    """The link goes down for 5 s after the episode's first step: the episode ends within
    `EPISODE_END_S`, picked (confirmed by the step's outcome) or failed with a reason,
    never hung; then a second episode on the same cell ends the same way, with steps and
    not for want of a service (the GPU server is reached again)."""
    log = cell.logs / "episode-1.log"
    proc = _episode(cell, log, max_picks=6)
    try:
        deadline = time.monotonic() + FIRST_STEP_S
        while not STEP.search(log.read_text()):
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        cell.link.set_robot_end(up=False)
        try:
            mid_episode = proc.poll() is None
            time.sleep(OUTAGE_S)
        finally:
            cell.link.set_robot_end(up=True)
        rc = _wait(proc, EPISODE_END_S, log)
    finally:
        stop([proc])
    assert mid_episode, f"the episode ended before the outage:\n{log.read_text()}"
    _ended_with_reason(rc, log.read_text())

    log = cell.logs / "episode-2.log"
    proc = _episode(cell, log, max_picks=2)
    try:
        rc = _wait(proc, SECOND_EPISODE_S, log)
    finally:
        stop([proc])
    out = log.read_text()
    _, reason = _ended_with_reason(rc, out)
    assert reason != "service_error" and STEP.search(out), out
