"""The supervisor over real processes: readiness, restarts with backoff, clean stop."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from protocol.bus import Bus
from protocol.errors import ConfigError, RequestTimeout
from protocol.keys import Keys
from protocol.messages import HealthReply, HealthRequest
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.status import live_services
from services.launch.supervisor import REPO_ROOT, Supervisor

ECHO = "tests.launch.echo_service"
NS = "launchtest"
READY_S = 15.0


def _manifest(*specs: ServiceSpec) -> Manifest:
    return Manifest(specs, name="test")


def _alive(pid: int) -> bool:
    """Whether `pid` is a running (not zombie) process."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _until(condition, timeout_s: float, what: str) -> None:
    """Poll `condition` (a state check, not a timing guess) until true or fail the test."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"{what} within {timeout_s} s")
        time.sleep(0.05)


def _ping(connect: str, service: str = "echo") -> HealthReply:
    with Bus.connect(connect, "test") as bus:
        return bus.call(Keys(NS).endpoint(service, "ping"), HealthRequest(), HealthReply, 5.0)


def test_two_replicas_hold_tokens(router, tmp_path):
    """Two replicas start as two processes and both liveliness tokens appear."""
    manifest = _manifest(ServiceSpec("echo", ECHO, replicas=2))
    with Supervisor(manifest, router.endpoint, NS, tmp_path) as sup:
        sup.wait_ready(READY_S)
        pids = sup.pids()
        with Bus.connect(router.endpoint, "test") as bus:
            live = live_services(bus, NS)
    assert live == [(NS, "echo", "echo-0"), (NS, "echo", "echo-1")]
    assert sorted(pids) == ["echo-0", "echo-1"]
    assert len(set(pids.values())) == 2
    assert "[echo] ready" in (tmp_path / "echo-1.log").read_text()


def test_killed_service_restarts_and_answers(router, tmp_path):
    """A SIGKILLed service is restarted, reported, and answers from its new process."""
    events: list[str] = []
    manifest = _manifest(ServiceSpec("echo", ECHO))
    with Supervisor(manifest, router.endpoint, NS, tmp_path, on_event=events.append) as sup:
        sup.wait_ready(READY_S)
        old = sup.pids()["echo-0"]
        assert _ping(router.endpoint).detail["pid"] == str(old)
        sup.kill("echo")
        _until(lambda: sup.pids().get("echo-0", old) != old, 10.0, "no new echo process")
        sup.wait_ready(READY_S)
        new = sup.pids()["echo-0"]
        reply = _ping(router.endpoint)
        restarts = sup.restarts()
    assert reply.detail["pid"] == str(new)
    assert new != old
    assert restarts == {"echo-0": 1}
    assert events == ["[launcher] echo exited with code -9; restarting in 0.5 s (restart 1)"]


def test_crash_loop_backs_off(router, tmp_path):
    """A service that keeps crashing is restarted with a delay that doubles each time."""
    events: list[str] = []
    spec = ServiceSpec("crashy", ECHO, ("--service-name", "crashy", "--crash-after", "0.1"))
    with Supervisor(_manifest(spec), router.endpoint, NS, tmp_path, on_event=events.append):
        _until(lambda: len(events) >= 3, 15.0, "fewer than 3 restarts reported")
    assert events[:3] == [
        f"[launcher] crashy exited with code 3; restarting in {d} s (restart {i})"
        for i, d in ((1, "0.5"), (2, "1"), (3, "2"))
    ]


def test_stop_leaves_no_processes(router, tmp_path):
    """stop() ends every service and the SIGTERM-ignoring grandchild it spawned."""
    spec = ServiceSpec("echo", ECHO, ("--spawn-child",), replicas=2)
    sup = Supervisor(_manifest(spec), router.endpoint, NS, tmp_path)
    with sup:
        sup.wait_ready(READY_S)
        pids = list(sup.pids().values())
        child = int(_ping(router.endpoint).detail["child_pid"])
        assert all(_alive(p) for p in [*pids, child])
    _until(lambda: not _alive(child), 5.0, "grandchild still alive")  # init reaps it
    assert [p for p in pids if _alive(p)] == []
    assert sup.pids() == {}


def test_wait_ready_names_missing_module(router, tmp_path):
    """wait_ready times out naming the service whose module does not exist, with its log."""
    manifest = _manifest(
        ServiceSpec("echo", ECHO), ServiceSpec("ghost", "tests.launch.no_such_service")
    )
    sup = Supervisor(manifest, router.endpoint, NS, tmp_path, on_event=lambda _: None)
    with sup, pytest.raises(RequestTimeout) as err:
        sup.wait_ready(3.0)
    message = str(err.value)
    assert err.value.evidence["missing"] == ["ghost-0"]
    assert "1 service instance(s) did not come up within 3.0 s: ghost (ghost-0)" in message
    assert "No module named tests.launch.no_such_service" in message
    assert "echo-0" not in message


def test_kill_unknown_name():
    """kill() of a name the manifest does not have raises ConfigError listing the instances."""
    sup = Supervisor(_manifest(ServiceSpec("echo", ECHO)), "tcp/127.0.0.1:1", NS)
    with pytest.raises(ConfigError) as err:
        sup.kill("motion")
    assert err.value.evidence["valid"] == ["echo-0"]


_SIGTERM_SCRIPT = """
import sys, threading
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import Supervisor, sigterm_exits
sigterm_exits()
manifest = Manifest((ServiceSpec("echo", "tests.launch.echo_service"),), name="test")
with Supervisor(manifest, sys.argv[1], "launchtest", sys.argv[2]) as sup:
    sup.wait_ready(15.0)
    print(sup.pids()["echo-0"], flush=True)
    threading.Event().wait()
"""


def test_sigterm_to_a_script_stops_the_services_it_started(router, tmp_path):
    """With `sigterm_exits`, SIGTERM unwinds the script's `with Supervisor` block: the
    service, in a session of its own, does not outlive the script."""
    script = subprocess.Popen(
        [sys.executable, "-c", _SIGTERM_SCRIPT, router.endpoint, str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=REPO_ROOT,
    )  # fmt: skip
    try:
        pid = int(script.stdout.readline())
        assert _alive(pid)
        script.terminate()
        assert script.wait(20.0) == 128 + signal.SIGTERM
        _until(lambda: not _alive(pid), 10.0, "the service stopped")
    finally:
        script.kill()


def test_services_do_linear_algebra_in_one_thread_unless_told(router, tmp_path, monkeypatch):
    """A service runs OpenBLAS single-threaded by default; the launcher's own setting and
    the supervisor's `env` win over that default."""
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    manifest = _manifest(ServiceSpec("echo", ECHO))
    threads = []
    for env, launcher in ((None, None), (None, "2"), ({"OPENBLAS_NUM_THREADS": "3"}, "2")):
        if launcher is not None:
            monkeypatch.setenv("OPENBLAS_NUM_THREADS", launcher)
        with Supervisor(manifest, router.endpoint, NS, tmp_path, env=env) as sup:
            sup.wait_ready(READY_S)
            threads.append(_ping(router.endpoint).detail["openblas_threads"])
    assert threads == ["1", "2", "3"]
