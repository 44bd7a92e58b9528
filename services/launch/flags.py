"""Flag values shared by the `torc` commands: checked by argparse, so a bad one is one line.

Also the one way the commands open a client bus, so that a router that is not there is
reported with what to do about it (`torc up`, `--connect`) instead of Zenoh's own words.
"""

from __future__ import annotations

import argparse
import re

from protocol.bus import Bus
from protocol.errors import ConfigError, ServiceUnavailable
from protocol.keys import check_name

# Zenoh's locator form, restricted to what torc deploys over: <protocol>/<host>:<port>.
_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_ENDPOINT = re.compile(
    rf"^(?P<proto>{'|'.join(_PROTOCOLS)})/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>\d+)$"
)
_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):\d+$")


def endpoint(value: str) -> str:
    """A Zenoh endpoint ``tcp/HOST:PORT`` (argparse type).

    Raises:
        argparse.ArgumentTypeError: `value` is not of that form; the message shows the
            form and, for a bare ``HOST:PORT``, the endpoint that was probably meant.
    """
    match = _ENDPOINT.match(value)
    if match and 1 <= int(match["port"]) <= 65535:
        return value
    hint = f"; did you mean tcp/{value}?" if _HOST_PORT.match(value) else ""
    raise argparse.ArgumentTypeError(
        f"{value!r} is not an endpoint of the form tcp/HOST:PORT "
        f"(e.g. tcp/127.0.0.1:7447; protocols {', '.join(_PROTOCOLS)}; port 1..65535){hint}"
    )


def name(value: str) -> str:
    """A key segment: namespace or policy name (argparse type)."""
    try:
        return check_name(value, "name")
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(exc.message) from None


def positive_int(value: str) -> int:
    """An integer >= 1 (argparse type)."""
    try:
        number = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not an integer") from None
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {number}")
    return number


def positive_float(value: str) -> float:
    """A number > 0, e.g. a timeout in [s] (argparse type)."""
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a number") from None
    if not number > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return number


def connect(at: str, what: str, secure: str | None = None) -> Bus:
    """A client bus on the router at `at` (`secure`: a host folder of ``torc secure init``).

    Raises:
        ServiceUnavailable: no router answers there (or, secured, it refused the login);
            the message says how to start one and how to point the command at another.
    """
    try:
        return Bus.connect(at, what, secure=secure)
    except ServiceUnavailable as exc:
        if secure is not None:
            raise ServiceUnavailable(
                f"cannot connect to {at} with --secure {secure}: no router answers there, "
                "or it refused this host's certificate or login (a folder of another "
                "`torc secure init`?); a secured router is started with `torc router "
                "--secure DIR` or `torc up --secure DIR`"
            ) from exc
        raise ServiceUnavailable(
            f"no router answers at {at}: start the cell with `torc up` (or a bare router "
            "with `torc router`), or give a running router with --connect tcp/HOST:PORT"
        ) from exc
