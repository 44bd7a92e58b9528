"""Two hosts over a real link: a secured router in one network namespace, a service in another.

Two network namespaces joined by a veth pair stand in for the robot PC (router) and the GPU
server (a service, with the GPU server's own certificate). Needs root and ``ip netns``;
skipped with the reason otherwise. The namespaces and their addresses are created here
and deleted after.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from services.launch.secure import init
from services.launch.supervisor import REPO_ROOT

pytestmark = pytest.mark.slow
NS = "twohosts"
TAG = f"{os.getpid() % 100000}"
ROBOT, GPU = f"torc-r{TAG}", f"torc-g{TAG}"  # namespace names
SUBNET = f"10.213.{os.getpid() % 200}"
ROBOT_IP, GPU_IP = f"{SUBNET}.1", f"{SUBNET}.2"
ROUTER = f"tls/{ROBOT_IP}:7447"
UP_S = 60.0  # wait for the router and the service [s]


def _ip(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *argv], capture_output=True, text=True, timeout=10.0)


def _netns_reason() -> str:
    """Why the test cannot run here ('' when it can)."""
    if shutil.which("ip") is None:
        return "the `ip` command is not installed"
    if os.geteuid() != 0:
        return "creating network namespaces needs root"
    probe = _ip("netns", "add", f"torc-p{TAG}")
    if probe.returncode != 0:
        return f"`ip netns add` failed: {probe.stderr.strip()}"
    _ip("netns", "del", f"torc-p{TAG}")
    return ""


def _make_link() -> None:
    """Two namespaces, a veth pair between them, an address on each end."""
    veth_r, veth_g = f"tvr{TAG}", f"tvg{TAG}"
    steps = [
        ("netns", "add", ROBOT),
        ("netns", "add", GPU),
        ("link", "add", veth_r, "type", "veth", "peer", "name", veth_g),
        ("link", "set", veth_r, "netns", ROBOT),
        ("link", "set", veth_g, "netns", GPU),
        ("-n", ROBOT, "addr", "add", f"{ROBOT_IP}/24", "dev", veth_r),
        ("-n", GPU, "addr", "add", f"{GPU_IP}/24", "dev", veth_g),
        ("-n", ROBOT, "link", "set", veth_r, "up"),
        ("-n", GPU, "link", "set", veth_g, "up"),
        ("-n", ROBOT, "link", "set", "lo", "up"),
        ("-n", GPU, "link", "set", "lo", "up"),
    ]
    for step in steps:
        done = _ip(*step)
        if done.returncode != 0:
            raise RuntimeError(f"ip {' '.join(step)}: {done.stderr.strip()}")


def _in(netns: str, *argv: str, log: Path) -> subprocess.Popen:
    """Start `argv` (a Python module and its flags) in network namespace `netns`."""
    with log.open("wb") as out:
        return subprocess.Popen(
            ["ip", "netns", "exec", netns, sys.executable, "-m", *argv],
            stdout=out, stderr=subprocess.STDOUT, cwd=REPO_ROOT, start_new_session=True,
            env=dict(os.environ, PYTHONPATH=str(REPO_ROOT), PYTHONUNBUFFERED="1"),
        )  # fmt: skip


def _status(netns: str, folder: Path, router: str = ROUTER) -> subprocess.CompletedProcess:
    """`torc status --secure folder` run in `netns` against `router`."""
    return subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, "-m", "services.launch.cli", "status",
         "--connect", router, "--ns", NS, "--secure", str(folder), "--timeout", "3"],
        capture_output=True, text=True, timeout=60.0, cwd=REPO_ROOT,
    )  # fmt: skip


def _wait_for(proc: subprocess.Popen, log: Path, text: str) -> None:
    """Poll `log` until it contains `text`; raise with the log if `proc` exits or UP_S passes."""
    deadline = time.monotonic() + UP_S
    while text not in log.read_text():
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError(f"no {text!r} in {log.name}:\n{log.read_text()}")
        time.sleep(0.2)  # poll period of a process in another namespace


@dataclass(frozen=True)
class Hosts:
    """The two-host setup: the secured cell's folder and another CA's."""

    secure: Path
    foreign: Path


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> Iterator[Hosts]:
    """The router (robot PC) and the echo service (GPU server) up in their namespaces."""
    reason = _netns_reason()
    if reason:
        pytest.skip(reason)
    root = tmp_path_factory.mktemp("twohosts")
    init(root / "cell", f"robot-pc={ROBOT_IP},gpu-server={GPU_IP}", services=["echo"])
    init(root / "foreign", f"robot-pc={ROBOT_IP},gpu-server={GPU_IP}", services=["echo"])
    procs: list[subprocess.Popen] = []
    try:
        _make_link()
        procs.append(_in(
            ROBOT, "services.launch.cli", "router", "--listen", ROUTER,
            "--secure", str(root / "cell" / "robot-pc"), log=root / "router.log",
        ))  # fmt: skip
        _wait_for(procs[0], root / "router.log", "listening on")
        procs.append(_in(
            GPU, "tests.launch.echo_service", "--connect", ROUTER, "--ns", NS,
            "--instance", "echo-0", "--secure", str(root / "cell" / "gpu-server"),
            log=root / "echo.log",
        ))  # fmt: skip
        _wait_for(procs[1], root / "echo.log", "ready")
        yield Hosts(root / "cell", root / "foreign")
    finally:
        for proc in procs:
            with_group = proc.pid
            try:
                os.killpg(with_group, signal.SIGTERM)
                proc.wait(timeout=10.0)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(with_group, signal.SIGKILL)
                proc.wait()
        _ip("netns", "del", ROBOT)
        _ip("netns", "del", GPU)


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
    proc = _in(
        GPU, "services.launch.cli", "router", "--listen", "tls/0.0.0.0:7448",
        "--secure", str(hosts.secure / "robot-pc"), log=log,
    )  # fmt: skip
    try:
        _wait_for(proc, log, "listening on")
        named = _status(GPU, hosts.secure / "gpu-server", router="tls/127.0.0.1:7448")
        unnamed = _status(GPU, hosts.secure / "gpu-server", router=f"tls/{GPU_IP}:7448")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert named.returncode == 0 and "no live services" in named.stdout, named.stderr
    assert unnamed.returncode == 2
    assert "refused this host's certificate or login" in unnamed.stderr
