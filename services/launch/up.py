"""The `torc up`, `torc status` and `torc router` sub-commands (registered by the main CLI)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from protocol.bus import Bus, open_session, router_config
from protocol.errors import TorcError
from protocol.keys import check_name
from protocol.router import Router
from protocol.secure import secure_router_config, tls_endpoint
from services.console.launch import add_console_args, args_of, with_console
from services.grasp.launch_flags import add_grasp_processes_arg, with_grasp_processes
from services.launch import flags
from services.launch.manifest import Manifest, check_modules, load_manifest
from services.launch.secure import add_secure_arg
from services.launch.status import HEALTH_TIMEOUT_S, format_status, service_status
from services.launch.supervisor import REPO_ROOT, Supervisor
from services.perception.backends import (
    add_segmentation_arg,
    perception_flags,
    with_perception_flags,
)
from services.vlm_gateway.config import add_vlm_args, vlm_flags, with_vlm_flags

DEFAULT_PORT = 7447
DEFAULT_NS = "cell0"
DEFAULT_MANIFEST = "deploy/one_machine.toml"
DEFAULT_LOG_DIR = "out/logs"
DEFAULT_READY_TIMEOUT_S = 60.0
DEFAULT_CONNECT = f"tcp/127.0.0.1:{DEFAULT_PORT}"


def _say(line: str) -> None:
    print(line, flush=True)


@contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while the block runs; the old handlers come back after."""
    stop = threading.Event()
    old = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield stop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def manifest_path(value: str) -> Path:
    """`value` as given, or relative to the repository when it does not exist as given."""
    path = Path(value)
    if not path.exists() and not path.is_absolute() and (REPO_ROOT / path).exists():
        return REPO_ROOT / path
    return path


# ---------------------------------------------------------------- torc up


def add_up_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc up`."""
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"port of the in-process router (default {DEFAULT_PORT}); ignored with --connect",
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface the in-process router listens on (default 127.0.0.1)",
    )
    parser.add_argument(
        "--connect",
        type=flags.endpoint,
        default=None,
        help="use the router at this endpoint (tcp/HOST:PORT) instead of starting one",
    )
    parser.add_argument(
        "--ns", type=flags.name, default=DEFAULT_NS, help=f"cell namespace (default {DEFAULT_NS})"
    )
    parser.add_argument(
        "--manifest",
        default=DEFAULT_MANIFEST,
        help=f"launch manifest TOML (default {DEFAULT_MANIFEST})",
    )
    parser.add_argument(
        "--log-dir",
        default=DEFAULT_LOG_DIR,
        help=f"per-service log files go here (default {DEFAULT_LOG_DIR}); '-': this terminal",
    )
    parser.add_argument(
        "--ready-timeout",
        type=flags.positive_float,
        default=DEFAULT_READY_TIMEOUT_S,
        help=f"how long to wait for every service [s] (default {DEFAULT_READY_TIMEOUT_S:g})",
    )
    add_segmentation_arg(parser)
    add_grasp_processes_arg(parser)
    add_console_args(parser)
    add_vlm_args(parser, with_defaults=False)
    add_secure_arg(parser)


def cmd_up(args: argparse.Namespace) -> int:
    """Run `torc up`: a router (or `--connect`) and every service of the manifest.

    Blocks until SIGINT/SIGTERM, then stops the services and closes the router last.

    Returns:
        0 after a clean stop, 1 when a service did not come up, 2 on a bad manifest,
        130 when interrupted while starting.
    """
    try:
        check_name(args.ns, "namespace")
        manifest = with_vlm_flags(load_manifest(manifest_path(args.manifest)), vlm_flags(args))
        manifest = with_perception_flags(manifest, perception_flags(args))
        manifest = with_grasp_processes(manifest, args)
        check_modules(manifest, [str(REPO_ROOT), *sys.path])
        manifest, console = with_console(manifest, *args_of(args))
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    log_dir = None if args.log_dir == "-" else Path(args.log_dir)
    with stop_on_signals() as stop:
        router = None
        try:
            if args.connect is None:
                router = Router(args.port, args.host, secure=args.secure)
                connect = router.endpoint.replace("0.0.0.0", "127.0.0.1")
                _say(f"[launcher] router listening on {router.endpoint}")
            else:
                connect = args.connect
                flags.connect(connect, "launcher", args.secure).close()  # before starting
            return _run(manifest, connect, args, log_dir, stop, console)
        except TorcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        finally:
            if router is not None:
                router.close()
                _say("[launcher] router closed")


def _run(
    manifest: Manifest,
    connect: str,
    args: argparse.Namespace,
    log_dir: Path | None,
    stop: threading.Event,
    console: str = "",
) -> int:
    supervisor = Supervisor(manifest, connect, args.ns, log_dir, secure=args.secure)
    try:
        supervisor.start()
        n = len(supervisor.instances())
        where = f"logs in {log_dir}" if log_dir is not None else "logs on this terminal"
        _say(f"[launcher] starting {n} process(es) of {manifest.name!r} in ns {args.ns!r}, {where}")
        supervisor.wait_ready(args.ready_timeout, cancel=stop)
        if stop.is_set():
            return 130
        with Bus.connect(connect, "launcher", secure=args.secure) as bus:
            _say(format_status(service_status(bus, args.ns)))
        if console:
            _say(f"[launcher] console: {console}")
        _say(f"[launcher] all services up on {connect}; Ctrl-C stops them")
        stop.wait()
        return 0
    finally:
        _say("[launcher] stopping services")
        supervisor.stop()


# ---------------------------------------------------------------- torc status


def add_status_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc status`."""
    parser.add_argument(
        "--connect",
        type=flags.endpoint,
        default=DEFAULT_CONNECT,
        help=f"router endpoint to ask (default {DEFAULT_CONNECT})",
    )
    parser.add_argument(
        "--ns", type=flags.name, default=None, help="only this namespace (default: all)"
    )
    parser.add_argument(
        "--timeout",
        type=flags.positive_float,
        default=HEALTH_TIMEOUT_S,
        help=f"wait for health replies [s] (default {HEALTH_TIMEOUT_S:g})",
    )
    add_secure_arg(parser)


def cmd_status(args: argparse.Namespace) -> int:
    """Print a table of the live services and their health (the planner's with its active
    policy). Returns the exit code."""
    try:
        with flags.connect(args.connect, "status", args.secure) as bus:
            rows = service_status(bus, args.ns, args.timeout)
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_status(rows))
    return 0


# ---------------------------------------------------------------- torc router


def add_router_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc router`."""
    parser.add_argument(
        "--listen",
        type=flags.endpoint,
        default=DEFAULT_CONNECT,
        help=f"endpoint to listen on (default {DEFAULT_CONNECT}; tcp/0.0.0.0:PORT for others)",
    )
    add_secure_arg(parser)


def cmd_router(args: argparse.Namespace) -> int:
    """Run a Zenoh router until SIGINT/SIGTERM. Returns the exit code."""
    with stop_on_signals() as stop:
        try:
            cfg = (
                router_config(args.listen)
                if args.secure is None
                else secure_router_config(args.listen, args.secure)
            )
            session = open_session(cfg, "router")
        except TorcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        try:
            where = args.listen if args.secure is None else tls_endpoint(args.listen) + " (secured)"
            _say(f"[router] listening on {where}; Ctrl-C stops it")
            stop.wait()
        finally:
            session.close()
            _say("[router] closed")
    return 0
