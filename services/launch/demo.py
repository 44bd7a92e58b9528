"""`torc demo`: one episode with every service in its own process, pictures and a summary."""

from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
import typing
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import TorcError
from protocol.router import Router
from services.launch.manifest import load_manifest
from services.launch.supervisor import Supervisor
from services.launch.up import DEFAULT_MANIFEST, manifest_path, stop_on_signals
from services.sim.variation import add_variation_args, sim_flags, with_sim_flags
from services.vlm_gateway.config import add_vlm_args, vlm_flags, with_vlm_flags

EPISODE_TIMEOUT_S = 1800.0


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
    parser.add_argument("--max-picks", type=int, default=10, help="pick budget (default 10)")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="step pictures, logs")
    parser.add_argument("--port", type=int, default=0, help="router port (default: a free one)")
    parser.add_argument("--ns", default="demo", help="cell namespace (default demo)")
    parser.add_argument("--manifest", default=DEFAULT_MANIFEST, help="services to start")
    parser.add_argument("--ready-timeout", type=float, default=120.0, help="[s] to come up")
    add_variation_args(
        parser, perturb_mm=0.0, perturb_deg=0.0,
        why="; the demo shows the scene as its file has it",
    )  # fmt: skip
    add_vlm_args(parser, with_defaults=False)


def format_step(record: m.StepRecord) -> str:
    """One line per step: choice, outcome, counters and time per service."""
    per = " ".join(f"{k} {v:.1f}s" for k, v in sorted(record.service_s.items()))
    seen = "visible" if record.target_visible else "hidden"
    vlm = record.vlm
    asked = f"; VLM {vlm.calls} call(s), {vlm.cached} from the cache" if vlm.calls else ""
    fallback = f"; chosen by fallback {record.fallback}" if record.fallback else ""
    return (
        f"step {record.step}: {record.policy:>7} -> object {record.object_id} "
        f"({record.object_name}) {record.outcome}; picks {record.picks}, drops {record.drops}, "
        f"target {seen}{asked}{fallback}; {record.step_s:.1f} s [{per}]"
    )


def cmd_demo(args: argparse.Namespace) -> int:
    """Start a router and every service, run one episode, write pictures, print a summary."""
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    try:
        manifest = with_sim_flags(load_manifest(manifest_path(args.manifest)), sim_flags(args))
        manifest = with_vlm_flags(manifest, vlm_flags(args))
        K.check_name(args.ns, "namespace")
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    port = args.port or free_port()
    with stop_on_signals() as stop, Router(port) as router:
        sup = Supervisor(manifest, router.endpoint, args.ns, out / "logs")
        try:
            sup.start()
            print(f"[demo] starting {len(sup.instances())} services (logs in {out / 'logs'})")
            sup.wait_ready(args.ready_timeout, cancel=stop)
            if stop.is_set():
                return 130
            with Bus.connect(router.endpoint, "demo") as bus:
                return _episode(bus, args, out, stop)
        except TorcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        finally:
            sup.stop()


def _episode(bus: Bus, args: argparse.Namespace, out: Path, stop: threading.Event) -> int:
    keys = K.Keys(args.ns)

    def on_step(event: m.StepEvent) -> None:
        print(format_step(event.record), flush=True)
        if event.snapshot_png:
            path = out / f"step_{event.record.step:02d}.png"
            path.write_bytes(event.snapshot_png)

    bus.subscribe(keys.events(), m.StepEvent, on_step)
    episode_id = f"{args.ns}-{int(time.time())}"
    print(f"[demo] episode {episode_id}: scene {args.scene!r}, policy {args.policy!r}")
    request = m.EpisodeRequest(
        scene=args.scene,
        policy=args.policy,
        seed=args.seed,
        max_picks=args.max_picks,
        episode_id=episode_id,
    )
    outcome: dict[str, object] = {}

    def run() -> None:
        try:
            outcome["result"] = bus.call(
                keys.endpoint(K.PLANNER, K.PLANNER_RUN), request, m.EpisodeResult,
                EPISODE_TIMEOUT_S,
            )  # fmt: skip
        except TorcError as exc:
            outcome["error"] = exc

    caller = threading.Thread(target=run, name="episode", daemon=True)
    caller.start()
    while caller.is_alive():
        if stop.wait(0.2):
            print("[demo] interrupted: stopping the services", flush=True)
            return 130
    if "error" in outcome:
        raise outcome["error"]  # type: ignore[misc]
    result = typing.cast(m.EpisodeResult, outcome["result"])
    time.sleep(0.2)  # let the last step event's subscriber callback finish printing
    print(summary(result))
    print(f"[demo] step pictures in {out}")
    return 0 if result.success else 1


def summary(result: m.EpisodeResult) -> str:
    """Episode summary: outcome, picks, drops and time (total and per step)."""
    status = "SUCCESS" if result.success else "FAILURE"
    per_step = result.total_s / max(1, len(result.steps))
    return (
        f"[demo] {status}: {result.reason} ({result.detail}); picks {result.picks}, "
        f"non-target drops {result.drops}, {result.total_s:.1f} s total, "
        f"{per_step:.1f} s per step"
    )
