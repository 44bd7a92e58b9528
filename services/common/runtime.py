"""Bind a service's handlers to its keys and run it until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable

from protocol import keys as K
from protocol.bus import Bus
from protocol.errors import TorcError
from protocol.messages import HealthRequest
from services.common.heap import releasing
from services.common.service import Endpoint, Service

log = logging.getLogger("torc.runtime")

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def bind(service: Service, bus: Bus, ns: str) -> list[str]:
    """Serve every endpoint of `service` (plus `health`) on `bus`; return the keys.

    Each request handler gives the heap memory it freed back to the system when it ends
    (`heap.releasing`), so that a service's resident memory stays at its working set.
    """
    keys = K.Keys(ns)
    served = []
    for ep in [*service.endpoints(), _health(service)]:
        key = keys.endpoint(service.name, ep.name)
        health = ep.name == K.HEALTH
        handler = ep.handler if health else releasing(ep.handler)
        bus.serve(key, ep.request, handler, control=health)
        served.append(key)
    bus.declare_alive(keys.alive(service.name, service.instance))
    return served


def _health(service: Service) -> Endpoint:
    return Endpoint(K.HEALTH, HealthRequest, service.health)


def run(
    service: Service,
    connect: str,
    ns: str,
    stop: threading.Event | None = None,
    secure: str | None = None,
    compress: bool = False,
) -> None:
    """Connect to the router, serve `service` until `stop` is set or a signal arrives.

    `secure`: a host folder of ``torc secure init``; the service logs in as its own role.
    `compress`: its calls send and ask for compressed large arrays (`protocol.bus`).
    """
    stop = stop or threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    bus = Bus.connect(
        connect,
        service.name,
        workers=service.workers,
        epoch=service.epoch,
        secure=secure,
        compress=compress,
    )
    try:
        service.on_connect(bus)
        served = bind(service, bus, ns)
        log.info("%s/%s ready on %s: %s", service.name, service.instance, connect, served)
        print(f"[{service.name}] ready (ns={ns}, pid={os.getpid()})", flush=True)
        stop.wait()
    finally:
        bus.close()
        service.close()


def _prog() -> str | None:
    """``python -m services.<name>`` when a service runs that way; None: argparse's default.

    Under ``-m`` argparse would call the program ``__main__.py``.
    """
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    module = spec.name.removesuffix(".__main__") if spec is not None else ""
    return f"python -m {module}" if module.startswith("services.") else None


def common_parser(description: str) -> argparse.ArgumentParser:
    """Argument parser with the flags every service takes."""
    parser = argparse.ArgumentParser(prog=_prog(), description=description)
    parser.add_argument(
        "--connect",
        default=DEFAULT_CONNECT,
        help=f"Zenoh router endpoint to connect to (default {DEFAULT_CONNECT})",
    )
    parser.add_argument("--ns", default="cell0", help="cell namespace (default cell0)")
    parser.add_argument("--instance", default=str(os.getpid()), help="instance id (default: pid)")
    parser.add_argument("--log-level", default="WARNING", help="Python log level")
    parser.add_argument(
        "--secure",
        metavar="DIR",
        default=None,
        help="host folder of `torc secure init`: mutual TLS, log in as this service's role "
        "(default: plain TCP)",
    )
    parser.add_argument(
        "--compress",
        action="store_true",
        help="send this service's requests with their large arrays Zstandard-compressed "
        "and ask for compressed replies: about 7x fewer bytes per step between hosts, for "
        "about 4 ms of CPU per 640x480 observation at each end (default: off, for one host)",
    )
    return parser


def service_main(
    description: str,
    build: Callable[[argparse.Namespace], Service],
    add_args: Callable[[argparse.ArgumentParser], None] | None = None,
    argv: list[str] | None = None,
) -> int:
    """Entry point of ``python -m services.<name>``: parse flags, build, run."""
    parser = common_parser(description)
    if add_args is not None:
        add_args(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(name)s %(levelname)s %(message)s")
    try:
        K.check_name(args.ns, "namespace")
        service = build(args)
        run(service, args.connect, args.ns, secure=args.secure, compress=args.compress)
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
