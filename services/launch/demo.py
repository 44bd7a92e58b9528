"""`torc demo`: one episode with every service in its own process, pictures and a summary."""

from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ConfigError, TorcError
from protocol.router import Router
from services.console.launch import add_console_args, args_of, with_console
from services.grasp.launch_flags import add_grasp_processes_arg, with_grasp_processes
from services.launch import flags
from services.launch.episode import follow_episode, format_step, summary
from services.launch.manifest import Manifest, load_manifest
from services.launch.secure import add_secure_arg
from services.launch.supervisor import Supervisor
from services.launch.up import DEFAULT_MANIFEST, manifest_path, stop_on_signals
from services.perception.backends import (
    add_segmentation_arg,
    perception_flags,
    with_perception_flags,
)
from services.sim.variation import add_variation_args, sim_flags, with_sim_flags
from services.vlm_gateway.config import add_vlm_args, vlm_flags, with_vlm_flags

__all__ = ["add_demo_args", "cmd_demo", "format_step", "free_port", "summary"]


def free_port() -> int:
    """A loopback TCP port nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def add_demo_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc demo`."""
    parser.add_argument("--scene", default="demo", help="scene name or .json path (default demo)")
    parser.add_argument("--policy", default="random", help="selection policy (default random)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument(
        "--max-picks", type=flags.positive_int, default=10, help="pick budget (default 10)"
    )
    parser.add_argument(
        "--out", type=Path, default=Path("out/demo"),
        help="step pictures and service logs go here (default out/demo)",
    )  # fmt: skip
    parser.add_argument("--port", type=int, default=0, help="router port (default: a free one)")
    parser.add_argument(
        "--ns", type=flags.name, default="demo", help="cell namespace (default demo)"
    )
    parser.add_argument(
        "--manifest", default=DEFAULT_MANIFEST,
        help=f"launch manifest TOML of the services to start (default {DEFAULT_MANIFEST})",
    )  # fmt: skip
    parser.add_argument(
        "--ready-timeout", type=flags.positive_float, default=120.0,
        help="how long to wait for every service to come up [s] (default 120)",
    )  # fmt: skip
    add_variation_args(
        parser, perturb_mm=0.0, perturb_deg=0.0,
        why="; the demo shows the scene as its file has it",
    )  # fmt: skip
    add_segmentation_arg(parser)
    add_grasp_processes_arg(parser)
    add_console_args(parser)
    add_vlm_args(parser, with_defaults=False)
    add_secure_arg(parser)


def scene_flags(args: argparse.Namespace) -> tuple[str, ...]:
    """The simulator flags for `--scene`: a scene file's folder becomes the simulator's scene
    directory and `args.scene` its name (a reset takes names, not paths); a name needs none.

    Raises:
        ConfigError: `--scene` ends in .json but is no file.
    """
    path = Path(args.scene)
    if path.suffix != ".json":
        return ()
    if not path.is_file():
        raise ConfigError(f"--scene {args.scene}: no such scene file")
    args.scene = path.stem
    return ("--scene-dir", str(path.resolve().parent), "--scene", str(path.resolve()))


def cmd_demo(args: argparse.Namespace) -> int:
    """Start a router and every service, run one episode, write pictures, print a summary.

    With ``--secure DIR`` the router listens on TLS with DIR's logins and access control,
    every service logs in as its own role and the demo itself as the operator.

    Returns:
        0 when the target was retrieved, 1 when the episode failed or a service did not
        come up, 2 on bad flags (a manifest, scene or ``--secure`` folder that does not
        fit), 130 when interrupted.
    """
    try:
        manifest = with_sim_flags(load_manifest(manifest_path(args.manifest)), sim_flags(args))
        manifest = with_sim_flags(manifest, scene_flags(args))
        manifest = with_perception_flags(manifest, perception_flags(args))
        manifest = with_grasp_processes(manifest, args)
        manifest = with_vlm_flags(manifest, vlm_flags(args))
        K.check_name(args.ns, "namespace")
        check_policy(manifest, args.policy)
        manifest, console = with_console(manifest, *args_of(args))
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    port = args.port or free_port()
    with stop_on_signals() as stop:
        try:
            router = Router(port, secure=args.secure)
        except TorcError as exc:  # not a host folder of `torc secure init`, port taken
            print(f"error: {exc}", file=sys.stderr)
            return 2 if isinstance(exc, ConfigError) else 1
        with router:
            return _run(manifest, router.endpoint, args, console, stop)


def _run(
    manifest: Manifest, endpoint: str, args: argparse.Namespace, console: str, stop: threading.Event
) -> int:
    """Start the services on the router at `endpoint`, run the episode, stop the services."""
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    sup = Supervisor(manifest, endpoint, args.ns, out / "logs", secure=args.secure)
    try:
        sup.start()
        print(f"[demo] starting {len(sup.instances())} services (logs in {out / 'logs'})")
        sup.wait_ready(args.ready_timeout, cancel=stop)
        if stop.is_set():
            return 130
        if console:
            print(f"[demo] console: {console}", flush=True)
        with Bus.connect(endpoint, "demo", secure=args.secure) as bus:
            return _episode(bus, args, out, stop)
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        sup.stop()


def _episode(bus: Bus, args: argparse.Namespace, out: Path, stop: threading.Event) -> int:
    def on_step(event: m.StepEvent) -> None:
        print(format_step(event.record), flush=True)
        if event.snapshot_png:
            path = out / f"step_{event.record.step:02d}.png"
            path.write_bytes(event.snapshot_png)

    request = m.EpisodeRequest(
        scene=args.scene,
        policy=args.policy,
        seed=args.seed,
        max_picks=args.max_picks,
        episode_id=f"{args.ns}-{int(time.time())}",
    )
    print(f"[demo] episode {request.episode_id}: scene {args.scene!r}, policy {args.policy!r}")
    result = follow_episode(bus, args.ns, request, on_step, stop)
    if result is None:
        print("[demo] interrupted: stopping the services", flush=True)
        return 130
    print(summary(result))
    print(f"[demo] step pictures in {out}")
    return 0 if result.success else 1


def check_policy(manifest: Manifest, policy: str) -> None:
    """Raise `ConfigError` unless `manifest` starts the service of selection policy `policy`."""
    served = [s.name for s in manifest.services]
    if K.policy_service(policy) not in served:
        available = [n.removeprefix("policy/") for n in served if n.startswith("policy/")]
        raise ConfigError(
            f"policy {policy!r} is not in manifest {manifest.name!r}; "
            f"available: {', '.join(available) or 'none'}"
        )
