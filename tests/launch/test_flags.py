"""Flag values of the `torc` commands: bad ones are one-line argparse errors, not tracebacks."""

from __future__ import annotations

import argparse

import pytest

from protocol.errors import ServiceUnavailable
from services.launch import flags
from services.launch.cli import main
from tests.conftest import free_port


@pytest.mark.parametrize("value", ["tcp/127.0.0.1:7447", "tcp/robot-pc.lan:7447", "tcp/[::1]:7447"])
def test_an_endpoint_with_protocol_host_and_port_is_accepted(value):
    """``tcp/HOST:PORT`` (names, IPv4, bracketed IPv6) passes unchanged."""
    assert flags.endpoint(value) == value


def test_a_bare_host_port_is_refused_with_the_endpoint_meant():
    """``127.0.0.1:7447`` is refused, and the message suggests ``tcp/127.0.0.1:7447``."""
    with pytest.raises(argparse.ArgumentTypeError, match=r"did you mean tcp/127\.0\.0\.1:7447\?"):
        flags.endpoint("127.0.0.1:7447")


@pytest.mark.parametrize("value", ["tcp/127.0.0.1", "tcp/127.0.0.1:0", "tcp/h:70000", "serial/x:1"])
def test_an_endpoint_without_a_valid_port_or_protocol_is_refused(value):
    """A missing or out-of-range port and an unknown protocol are refused."""
    with pytest.raises(argparse.ArgumentTypeError, match="tcp/HOST:PORT"):
        flags.endpoint(value)


@pytest.mark.parametrize(
    "argv",
    [
        ["status", "--connect", "127.0.0.1:7447"],
        ["up", "--connect", "localhost:7447"],
        ["router", "--listen", "0.0.0.0:7447"],
        ["episode", "--scene", "demo", "--policy", "random", "--connect", "h:1"],
        ["policy", "list", "--connect", "h:1"],
    ],
)
def test_every_command_refuses_a_bare_endpoint_in_one_line(argv, capsys):
    """Each command with an endpoint flag exits 2 with a one-line error that names the flag."""
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err)
    assert "is not an endpoint of the form tcp/HOST:PORT" in err[-1]
    assert err[-1].split(": error: argument ")[1].startswith(("--connect", "--listen"))


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["episode", "--scene", "demo", "--policy", "random", "--max-picks", "0"], "--max-picks"),
        (["episode", "--scene", "demo", "--policy", "no/such"], "--policy"),
        (["policy", "use", "bad name"], "NAME"),
        (["status", "--ns", "a.b"], "--ns"),
        (["up", "--ready-timeout", "-1"], "--ready-timeout"),
    ],
)
def test_bad_flag_values_are_one_line_errors(argv, flag, capsys):
    """Out-of-range numbers and names that cannot be key segments exit 2, naming the flag."""
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert f"error: argument {flag}" in capsys.readouterr().err


def test_no_router_says_to_use_connect():
    """Connecting where no router listens raises `ServiceUnavailable` that names --connect."""
    where = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(ServiceUnavailable, match="--connect tcp/HOST:PORT") as info:
        flags.connect(where, "test")
    assert where in str(info.value) and "torc up" in str(info.value)


@pytest.mark.parametrize(
    "argv",
    [
        ["status"],
        ["policy", "list"],
        ["policy", "use", "random"],
        ["episode", "--scene", "demo", "--policy", "random"],
    ],
)
def test_commands_without_a_router_exit_with_the_hint(argv, capsys):
    """Status, policy and episode against a port with no router print the --connect hint."""
    code = main([*argv, "--connect", f"tcp/127.0.0.1:{free_port()}"])
    err = capsys.readouterr().err
    assert code in (1, 2)  # status keeps its historic 2; the new commands say 1 (not input)
    assert err.startswith("error: no router answers at tcp/127.0.0.1:")
    assert "--connect tcp/HOST:PORT" in err and len(err.strip().splitlines()) == 1
