"""Two hosts over a real link: a secured router in one network namespace, a service in another.

Two network namespaces joined by a veth pair stand in for the robot PC (router) and the GPU
server (a service, with the GPU server's own certificate). Needs root and ``ip netns``;
skipped with the reason otherwise. The namespaces and their addresses are created here
and deleted after.
"""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from services.launch.secure import init
from tests.security.netns import Link, netns_reason, run_in, start_in, stop, wait_for

pytestmark = pytest.mark.slow
NS = "twohosts"
LINK = Link.of("", 213)
ROBOT, GPU = LINK.robot, LINK.gpu  # namespace names
ROBOT_IP, GPU_IP = LINK.robot_ip, LINK.gpu_ip
ROUTER = f"tls/{ROBOT_IP}:7447"
UP_S = 60.0  # wait for the router and the service [s]


def _status(netns: str, folder: Path, router: str = ROUTER) -> subprocess.CompletedProcess:
    """`torc status --secure folder` run in `netns` against `router`."""
    return run_in(
        netns,
        ["services.launch.cli", "status", "--connect", router, "--ns", NS,
         "--secure", str(folder), "--timeout", "3"],
        timeout_s=60.0,
    )  # fmt: skip


@dataclass(frozen=True)
class Hosts:
    """The two-host setup: the secured cell's folder and another CA's."""

    secure: Path
    foreign: Path


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> Iterator[Hosts]:
    """The router (robot PC) and the echo service (GPU server) up in their namespaces."""
    reason = netns_reason()
    if reason:
        pytest.skip(reason)
    root = tmp_path_factory.mktemp("twohosts")
    init(root / "cell", f"robot-pc={ROBOT_IP},gpu-server={GPU_IP}", services=["echo"])
    init(root / "foreign", f"robot-pc={ROBOT_IP},gpu-server={GPU_IP}", services=["echo"])
    procs: list[subprocess.Popen] = []
    try:
        LINK.make()
        procs.append(start_in(ROBOT, [
            "services.launch.cli", "router", "--listen", ROUTER,
            "--secure", str(root / "cell" / "robot-pc"),
        ], root / "router.log"))  # fmt: skip
        wait_for(procs[0], root / "router.log", "listening on", UP_S)
        procs.append(start_in(GPU, [
            "tests.launch.echo_service", "--connect", ROUTER, "--ns", NS,
            "--instance", "echo-0", "--secure", str(root / "cell" / "gpu-server"),
        ], root / "echo.log"))  # fmt: skip
        wait_for(procs[1], root / "echo.log", "ready", UP_S)
        yield Hosts(root / "cell", root / "foreign")
    finally:
        stop(procs)
        LINK.delete()


def test_a_service_on_the_other_host_is_reached_over_tls(hosts):
    """The robot PC's `torc status --secure` sees the GPU server's service (its own
    certificate, across the veth link) and its health reply."""
    done = _status(ROBOT, hosts.secure / "robot-pc")
    assert done.returncode == 0, done.stderr
    rows = [line.split()[:3] for line in done.stdout.splitlines()[1:]]
    assert rows == [[NS, "echo", "echo-0"]]
    assert "error" not in done.stdout


def test_the_other_host_with_another_cas_folder_is_refused(hosts):
    """From the GPU server's namespace, a folder of another `torc secure init` (same host
    names and addresses, other CA) cannot connect: exit 2 saying the login was refused."""
    done = _status(GPU, hosts.foreign / "gpu-server")
    assert done.returncode == 2
    assert "refused this host's certificate or login" in done.stderr


def test_a_router_at_an_address_its_certificate_does_not_name_is_refused(hosts, tmp_path):
    """A router in the GPU server's namespace that presents the robot PC's certificate
    (valid, same CA; it names the robot PC's address and 127.0.0.1) is accepted at
    127.0.0.1 but refused at the GPU server's address: clients check the name, so one
    host's certificate cannot stand in for another host."""
    log = tmp_path / "other-router.log"
    proc = start_in(GPU, [
        "services.launch.cli", "router", "--listen", "tls/0.0.0.0:7448",
        "--secure", str(hosts.secure / "robot-pc"),
    ], log)  # fmt: skip
    try:
        wait_for(proc, log, "listening on", UP_S)
        named = _status(GPU, hosts.secure / "gpu-server", router="tls/127.0.0.1:7448")
        unnamed = _status(GPU, hosts.secure / "gpu-server", router=f"tls/{GPU_IP}:7448")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert named.returncode == 0 and "no live services" in named.stdout, named.stderr
    assert unnamed.returncode == 2
    assert "refused this host's certificate or login" in unnamed.stderr
