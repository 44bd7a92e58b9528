"""Live services from liveliness tokens, their health, and the status table."""

from __future__ import annotations

import pytest

from protocol.bus import Bus
from protocol.keys import Keys
from services.common.runtime import bind
from services.launch.status import ServiceStatus, format_status, live_services, service_status
from tests.launch.echo_service import EchoService


@pytest.fixture
def cells(router):
    """Two echo replicas serving in cellA, one in cellB, and a token-only `mute` in cellA."""
    buses = []
    for ns, instance in (("cellA", "echo-0"), ("cellA", "echo-1"), ("cellB", "echo-0")):
        bus = Bus.connect(router.endpoint, "echo")
        bind(EchoService(instance), bus, ns)
        buses.append(bus)
    mute = Bus.connect(router.endpoint, "mute")
    mute.declare_alive(Keys("cellA").alive("mute", "m-0"))
    buses.append(mute)
    client = Bus.connect(router.endpoint, "status")
    for ns, service, instance in (("cellA", "echo", "echo-1"), ("cellA", "mute", "m-0")):
        client.wait_alive(Keys(ns).alive(service, instance), timeout_s=5.0)
    yield client
    for bus in [client, *buses]:
        bus.close()


def test_live_services_all_namespaces(cells):
    """With no namespace, every cell's tokens are listed as (ns, service, instance)."""
    assert live_services(cells) == [
        ("cellA", "echo", "echo-0"),
        ("cellA", "echo", "echo-1"),
        ("cellA", "mute", "m-0"),
        ("cellB", "echo", "echo-0"),
    ]


def test_live_services_one_namespace(cells):
    """With a namespace, only that cell's tokens are listed."""
    assert live_services(cells, "cellB") == [("cellB", "echo", "echo-0")]


def test_health_of_every_replica(cells):
    """Each replica answers its own health; a token without a health endpoint gets an error."""
    rows = {(r.ns, r.service, r.instance): r for r in service_status(cells, timeout_s=1.0)}
    assert sorted(rows) == sorted(live_services(cells))
    for key in (("cellA", "echo", "echo-0"), ("cellA", "echo", "echo-1")):
        assert rows[key].version == "0.1.0"
        assert rows[key].uptime_s is not None and rows[key].uptime_s >= 0.0
        assert rows[key].error is None
    mute = rows[("cellA", "mute", "m-0")]
    assert mute.uptime_s is None
    assert mute.error == "no health reply within 1.0 s"


def test_format_status_table():
    """The table has a header, one row per instance, uptime and version or the error."""
    text = format_status(
        [
            ServiceStatus("cell0", "motion", "motion-0", 75.0, "0.1.0"),
            ServiceStatus("cell0", "policy/random", "policy-random-0", error="timeout"),
        ]
    )
    lines = text.splitlines()
    assert lines[0].split() == ["NS", "SERVICE", "INSTANCE", "UPTIME", "VERSION", "/", "ERROR"]
    assert lines[1].split() == ["cell0", "motion", "motion-0", "1", "min", "15", "s", "0.1.0"]
    assert lines[2].split() == [
        "cell0",
        "policy/random",
        "policy-random-0",
        "-",
        "error:",
        "timeout",
    ]
    assert format_status([]) == "no live services"


def test_cmd_status_prints_table(cells, router, capsys):
    """`torc status --ns cellB` prints the cell's one live instance with its version."""
    import argparse

    from services.launch.up import add_status_args, cmd_status

    parser = argparse.ArgumentParser()
    add_status_args(parser)
    code = cmd_status(parser.parse_args(["--connect", router.endpoint, "--ns", "cellB"]))
    lines = capsys.readouterr().out.splitlines()
    assert code == 0
    assert lines[1].split()[:3] == ["cellB", "echo", "echo-0"]
    assert lines[1].split()[-1] == "0.1.0"


def test_a_health_endpoint_that_does_not_answer_in_time_reads_like_a_missing_one(router):
    """A service whose health handler is stuck gets Zenoh's "Timeout" error; the table says it
    in the same words as for a token without a health endpoint, one wording per condition."""
    import threading

    from protocol import keys as K
    from protocol import messages as m

    release = threading.Event()

    def stuck(_req: m.HealthRequest) -> m.HealthReply:
        release.wait(5.0)
        raise RuntimeError("released")

    server = Bus.connect(router.endpoint, "stuck")
    server.serve(Keys("cellS").endpoint("stuck", K.HEALTH), m.HealthRequest, stuck, control=True)
    server.declare_alive(Keys("cellS").alive("stuck", "s-0"))
    client = Bus.connect(router.endpoint, "status")
    try:
        client.wait_alive(Keys("cellS").alive("stuck", "s-0"), timeout_s=5.0)
        (row,) = service_status(client, "cellS", timeout_s=0.5)
        assert row.error == "no health reply within 0.5 s"
    finally:
        release.set()
        client.close()
        server.close()
