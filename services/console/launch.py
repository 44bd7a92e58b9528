"""The console in a launch manifest: `torc up`, `torc demo` and `torc bench` start it this way.

Only the manifest's ``console`` entry is touched (its port, or dropped with ``--no-console``);
this module imports neither aiohttp nor Zenoh, so the commands stay quick to start.
"""

from __future__ import annotations

import argparse
import dataclasses
import socket

from protocol import keys as K
from protocol.errors import ConfigError
from services.launch.manifest import Manifest

DEFAULT_PORT = 8765  # as services.console.service.DEFAULT_PORT, without importing aiohttp


def add_console_args(parser: argparse.ArgumentParser) -> None:
    """``--console-port`` and ``--no-console``."""
    parser.add_argument(
        "--console-port",
        type=int,
        default=DEFAULT_PORT,
        help=f"port of the web console on 127.0.0.1 (default {DEFAULT_PORT})",
    )
    parser.add_argument("--no-console", action="store_true", help="do not start the web console")


def without(manifest: Manifest, *names: str) -> Manifest:
    """`manifest` less the services called `names`."""
    kept = tuple(s for s in manifest.services if s.name not in names)
    return dataclasses.replace(manifest, services=kept) if kept else manifest


def console_url(port: int) -> str:
    """The page's address for a console on loopback port `port`."""
    return f"http://127.0.0.1:{port}/"


def check_port_free(port: int) -> None:
    """Raise `ConfigError` when something already listens on loopback `port`."""
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise ConfigError(
                f"the console's port {port} is in use ({exc.strerror}): another console or "
                "program listens there; give --console-port N or --no-console"
            ) from None


def with_console(manifest: Manifest, port: int, enabled: bool) -> tuple[Manifest, str]:
    """`manifest` with its console on `port` (or without it); the page's URL ("" if none).

    Raises:
        ConfigError: `port` is out of range or already in use.
    """
    if not any(s.name == K.CONSOLE for s in manifest.services):
        return manifest, ""
    if not enabled:
        return without(manifest, K.CONSOLE), ""
    if not 1 <= port <= 65535:
        raise ConfigError(f"--console-port must lie in 1..65535, got {port}")
    check_port_free(port)
    return manifest.with_args(K.CONSOLE, ("--port", str(port))), console_url(port)


def args_of(args: argparse.Namespace) -> tuple[int, bool]:
    """(port, enabled) from the flags of `add_console_args`."""
    return args.console_port, not args.no_console
