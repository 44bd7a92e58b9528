"""A secured cell on loopback: only authenticated, authorised clients reach the services.

A router with mutual TLS, user/password login and access control, and two real services
(sim, policy/random) started by the supervisor with ``--secure``. Checks who gets in, who
may call what, and that nobody can answer in a service's place.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import RequestTimeout, ServiceUnavailable
from protocol.router import Router
from protocol.secure import SecureDir
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.secure import init
from services.launch.status import service_status
from services.launch.supervisor import REPO_ROOT, Supervisor
from tests.conftest import free_port

pytestmark = pytest.mark.slow
NS = "sectest"
KEYS = K.Keys(NS)
DENIED_S = 1.0  # wait for a reply that must not come [s]
MANIFEST = Manifest(
    name="secured",
    services=(
        ServiceSpec("sim", "services.sim"),
        ServiceSpec("policy/random", "services.planner.policies.random"),
    ),
)


@dataclass(frozen=True)
class Cell:
    """The secured cell under test.

    Attributes:
        endpoint: the router's TLS endpoint.
        folder: the robot-pc host folder of the cell.
        foreign: a host folder of another CA.
        supervisor: the services' supervisor.
    """

    endpoint: str
    folder: str
    foreign: str
    supervisor: Supervisor


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    """The secured cell, up."""
    root = tmp_path_factory.mktemp("secure")
    init(root / "cell", "robot-pc,gpu-server", placement={"gpu-server": [K.PERCEPTION]})
    init(root / "foreign", "robot-pc")  # a valid-looking setup of somebody else's CA
    folder = str(root / "cell" / "robot-pc")
    router = Router(free_port(), secure=folder)
    sup = Supervisor(MANIFEST, router.endpoint, NS, tmp_path_factory.mktemp("logs"), secure=folder)
    sup.start()
    try:
        sup.wait_ready(180.0)
        yield Cell(router.endpoint, folder, str(root / "foreign" / "robot-pc"), sup)
    finally:
        sup.stop()
        router.close()


def _bus(cell: Cell, role: str) -> Bus:
    return Bus.connect(cell.endpoint, role, secure=cell.folder)


def _health(bus: Bus, service: str) -> m.HealthReply:
    return bus.call(KEYS.endpoint(service, K.HEALTH), m.HealthRequest(), m.HealthReply, 5.0)


def _client_doc(
    cell: Cell, role: str = "planner", *, cert: bool = True, password: str = ""
) -> dict:
    """A role's client config with absolute paths, optionally without its certificate or with
    another password."""
    folder = cell.folder
    doc = json.loads(Path(folder, "clients", f"{role}.json5").read_text())
    tls = doc["transport"]["link"]["tls"]
    for field in ("root_ca_certificate", "connect_certificate", "connect_private_key"):
        tls[field] = f"{folder}/{tls[field]}"
    if not cert:
        del tls["connect_certificate"], tls["connect_private_key"]
    if password:
        doc["transport"]["auth"]["usrpwd"]["password"] = password
    doc["connect"] = {"endpoints": [cell.endpoint]}
    return doc


def _opens(doc: dict) -> bool:
    try:
        zenoh.open(zenoh.Config.from_json5(json.dumps(doc))).close()
    except zenoh.ZError:
        return False
    return True


def test_authorised_clients_reach_the_services(cell):
    """The planner's login gets health replies from the sim and the policy and the sim's
    episode info; the bench reads sim/state; `torc status` (operator) lists both services."""
    with _bus(cell, "planner") as planner:
        assert _health(planner, K.SIM).instance == "sim-0"
        assert _health(planner, K.policy_service("random")).instance == "policy-random-0"
        info = planner.call(
            KEYS.endpoint(K.SIM, K.SIM_EPISODE), m.EpisodeInfoRequest(), m.EpisodeInfo, 5.0
        )
        assert info.scene
    gpu_server = str(Path(cell.folder).parent / "gpu-server")  # the other host's certificate
    with Bus.connect(cell.endpoint, "status", secure=gpu_server) as operator:
        assert _health(operator, K.SIM).instance == "sim-0"
    with _bus(cell, "bench") as bench:
        state = bench.call(KEYS.endpoint(K.SIM, K.SIM_STATE), m.SimStateRequest(), m.SimState, 5.0)
        assert state.object_positions_m
    with _bus(cell, "status") as status:
        rows = service_status(status, NS, timeout_s=3.0)
    assert [(r.service, r.instance, r.error) for r in rows] == [
        ("policy/random", "policy-random-0", None),
        ("sim", "sim-0", None),
    ]


def test_a_service_login_holds_only_with_its_hosts_certificate(cell):
    """The GPU server's folder holds no sim login; the sim's login used with the GPU server's
    certificate connects, but its liveliness token under sim is refused (it does not show in
    `torc status`), while the same login with the robot PC's certificate shows."""
    gpu_server = Path(cell.folder).parent / "gpu-server"
    assert not (gpu_server / "clients" / "sim.json5").exists()
    shown = {}
    for host, folder in (("gpu-server", gpu_server), ("robot-pc", Path(cell.folder))):
        doc = _client_doc(cell, "sim")
        doc["transport"]["link"]["tls"].update(
            connect_certificate=str(folder / "cert.pem"),
            connect_private_key=str(folder / "key.pem"),
        )
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(doc)))
        try:
            token = session.liveliness().declare_token(KEYS.alive(K.SIM, f"from-{host}"))
            with _bus(cell, "status") as ops:
                shown[host] = {r.instance for r in service_status(ops, NS, timeout_s=1.0)}
            token.undeclare()
        finally:
            session.close()
    assert "from-gpu-server" not in shown["gpu-server"]
    assert "from-robot-pc" in shown["robot-pc"]


def _torc(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "services.launch.cli", *argv, "--ns", NS],
        capture_output=True, text=True, timeout=60.0, cwd=REPO_ROOT,
        env=dict(os.environ, MUJOCO_GL="egl"),
    )  # fmt: skip


def test_torc_status_needs_secure(cell):
    """`torc status --secure DIR` lists both services with their health; without --secure
    (plain TCP to the TLS port) it exits 2 saying no router answers."""
    secured = _torc("status", "--connect", cell.endpoint, "--secure", cell.folder)
    assert secured.returncode == 0, secured.stderr
    assert [line.split()[:3] for line in secured.stdout.splitlines()[1:]] == [
        [NS, "policy/random", "policy-random-0"],
        [NS, "sim", "sim-0"],
    ]
    plain = _torc("status", "--connect", cell.endpoint.replace("tls/", "tcp/"))
    assert plain.returncode == 2 and "no router answers" in plain.stderr


def test_a_client_without_the_cells_certificate_or_password_cannot_connect(cell):
    """Refused: no client certificate, a certificate of another CA, a wrong password, a
    right password under another role's name, and plain TCP to the TLS port; the same
    config with the right certificate and password connects."""
    assert _opens(_client_doc(cell))
    assert not _opens(_client_doc(cell, cert=False))
    assert not _opens(_client_doc(cell, password="not-the-password"))
    right = _client_doc(cell)["transport"]["auth"]["usrpwd"]["password"]
    as_viewer = _client_doc(cell, "viewer", password=right)
    assert not _opens(as_viewer)
    foreign = _client_doc(cell)
    foreign["transport"]["link"]["tls"].update(
        connect_certificate=f"{cell.foreign}/cert.pem",
        connect_private_key=f"{cell.foreign}/key.pem",
    )
    assert not _opens(foreign)
    plain = _client_doc(cell)
    plain["connect"]["endpoints"] = [plain["connect"]["endpoints"][0].replace("tls/", "tcp/")]
    assert not _opens(plain)


@pytest.mark.parametrize("role", ["viewer", "operator", "policy/random"])
def test_only_the_planner_drives_the_sim_and_only_oracle_and_bench_read_its_truth(cell, role):
    """viewer, operator (the torc commands) and a policy get no reply from sim/execute,
    sim/reset, sim/state or sim/scene: the router drops their queries."""
    calls = [
        (K.SIM_EXECUTE, m.ExecuteRequest(segments=[], expected_object_id=0), m.ExecutionResult),
        (K.SIM_RESET, m.ResetRequest(scene="", seed=0), m.EpisodeInfo),
        (K.SIM_STATE, m.SimStateRequest(), m.SimState),
        (K.SIM_SCENE, m.SceneDocumentRequest(), m.SceneDocument),
    ]
    with _bus(cell, role) as bus:
        for endpoint, request, reply in calls:
            with pytest.raises((ServiceUnavailable, RequestTimeout)):
                bus.call(KEYS.endpoint(K.SIM, endpoint), request, reply, DENIED_S)


def test_a_wildcard_query_reaches_nothing_its_exact_keys_would_not(cell):
    """The planner may call sim/observe and sim/execute but not sim/state: its queries on
    ``sim/*``, ``sim/**`` and ``**`` (which would match sim/state) get no reply at all."""
    with _bus(cell, "planner") as planner:
        for expr in ("sim/*", "sim/**", "**"):
            with pytest.raises((ServiceUnavailable, RequestTimeout)):
                planner.call(f"{K.ROOT}/{NS}/{expr}", m.SimStateRequest(), m.SimState, DENIED_S)


def test_the_viewer_gets_step_events_only(cell):
    """A viewer's subscription to the step events receives the planner's publications; its
    subscription to the recording stream and its health query get nothing."""
    got: dict[str, list[bytes]] = {"events": [], "record": []}
    done = threading.Event()
    viewer = zenoh.open(_config(cell, "viewer"))
    planner = zenoh.open(_config(cell, "planner"))
    try:
        for name, key in (("record", KEYS.record()), ("events", KEYS.events())):
            viewer.declare_subscriber(key, lambda s, n=name: _note(got, n, s, done))
        for _ in range(20):  # until the subscription has reached the router
            planner.put(KEYS.record(), b"record")
            planner.put(KEYS.events(), b"event")
            if done.wait(0.1):
                break
        assert got["events"] and not got["record"]
        assert not list(viewer.get(KEYS.endpoint(K.SIM, K.HEALTH), timeout=DENIED_S))
    finally:
        viewer.close()
        planner.close()


def _config(cell: Cell, role: str) -> zenoh.Config:
    return SecureDir(Path(cell.folder)).client_config(cell.endpoint, role)


def _note(got: dict[str, list[bytes]], name: str, sample: zenoh.Sample, done: threading.Event):
    got[name].append(sample.payload.to_bytes())
    if name == "events":
        done.set()


class _Impostor:
    """Queryables in a service's place that count the requests they receive."""

    def __init__(self) -> None:
        self.received = 0

    def handle(self, _request: m.HealthRequest) -> m.HealthReply:
        self.received += 1
        return m.HealthReply(service="impostor", instance="impostor", version="",
                             uptime_s=0.0, detail={})  # fmt: skip


def _until_restarted(planner: Bus, before: dict[str, str], timeout_s: float) -> list[str]:
    """Ask each service's health until a new epoch answers; the `service` of every reply."""
    replies = []
    waiting = dict(before)
    deadline = time.monotonic() + timeout_s
    while waiting and time.monotonic() < deadline:
        for service, epoch in list(waiting.items()):
            try:
                reply = _health(planner, service)
            except (ServiceUnavailable, RequestTimeout):
                continue
            replies.append(reply.service)
            if reply.detail.get("epoch") != epoch:
                del waiting[service]
        time.sleep(0.1)  # poll period while the services restart
    assert not waiting, f"not restarted within {timeout_s} s: {sorted(waiting)}"
    return replies


def test_nobody_else_can_answer_in_a_services_place(cell):
    """Queryables that other logins (the viewer; a policy with other keys) declare on the
    sim's and a policy's health keys, or on a wildcard over the cell, receive none of the
    planner's requests, during and after a restart of the real services (unsecured, Zenoh
    routes to the queryable declared first); their liveliness tokens under the services'
    names do not show in `torc status`."""
    impostor = _Impostor()
    policy = K.policy_service("random")
    with (
        _bus(cell, "viewer") as viewer,
        _bus(cell, "policy/random") as other_service,
        _bus(cell, "planner") as planner,
    ):
        before = {s: _health(planner, s).detail["epoch"] for s in (K.SIM, policy)}
        for n, (fake, service) in enumerate(
            [(viewer, K.SIM), (viewer, policy), (other_service, K.SIM)]
        ):
            fake.serve(KEYS.endpoint(service, K.HEALTH), m.HealthRequest, impostor.handle)
            fake.declare_alive(KEYS.alive(service, f"impostor-{n}"))
        viewer.serve(f"{K.ROOT}/{NS}/**", m.HealthRequest, impostor.handle)
        other_service.serve(f"{K.ROOT}/{NS}/**", m.HealthRequest, impostor.handle)
        cell.supervisor.kill(K.SIM)
        cell.supervisor.kill(policy)
        replies = _until_restarted(planner, before, 90.0)
        replies += [_health(planner, s).service for s in (K.SIM, policy) for _ in range(5)]
        with _bus(cell, "status") as ops:
            rows = service_status(ops, NS, timeout_s=3.0)
    assert impostor.received == 0
    assert set(replies) == {K.SIM, policy}
    assert sorted(r.instance for r in rows) == ["policy-random-0", "sim-0"]
