"""`torc cell`: benchmark cells on this host that join another host's `torc bench`.

Each cell is a full set of services under its own namespace (``<prefix>-<k>``), started and
restarted by a supervisor as in `torc up`, connected to the bench's router. Once its
services are up, each cell announces itself (`services.bench.announce`): the bench finds
it, checks that it runs the same code, simulator flags and scene files, and gives it
episodes until the run ends; then the cells wait for the next run, until Ctrl-C.
"""

from __future__ import annotations

import argparse
import re
import socket
import sys
import time
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ConfigError, TorcError
from services.bench.announce import CellInfo, scene_hashes
from services.bench.cells import bench_manifest
from services.bench.fingerprint import code_fingerprint
from services.bench.machine import cpu_description
from services.common.service import VERSION
from services.console.launch import without
from services.launch import flags
from services.launch.manifest import Manifest, load_manifest
from services.launch.secure import add_secure_arg
from services.launch.supervisor import Supervisor
from services.launch.up import DEFAULT_MANIFEST, manifest_path, stop_on_signals
from services.perception.backends import (
    add_segmentation_arg,
    perception_flags,
    with_perception_flags,
)
from services.sim.perturb import BENCH_SHIFT_M, BENCH_YAW_DEG
from services.sim.service import SCENE_DIR
from services.sim.variation import add_variation_args, sim_flags
from services.vlm_gateway.config import add_vlm_args, vlm_flags, with_vlm_flags

EPILOG = """examples:
  robot PC:     torc bench --connect tcp/0.0.0.0:7447 --cells 2 --out out/run
                (its own router on 7447, two cells here, and every cell that joins)
  other host:   torc cell --connect tcp/ROBOT-PC:7447 --cells 2
The cells must be started with the bench's --scenes, --perturb-mm, --perturb-deg and
--depth-noise, on a checkout of the same code: the bench refuses any other cell and says why.
"""
DEFAULT_LOG_DIR = "out/cell-logs"


def host_name() -> str:
    """This host's name as a key segment (letters, digits, '-', '_')."""
    return re.sub(r"[^A-Za-z0-9_\-]", "-", socket.gethostname()) or "host"


def cell_manifest(
    manifest: Manifest, sim: tuple[str, ...], scene_dir: Path, seen: tuple[str, ...] = ()
) -> Manifest:
    """What each bench cell runs: `manifest` set up as `torc bench` sets up its own cells
    (`bench_manifest`, perception flags `seen`), less the console and HUMAN (an expert sits
    at the bench's host)."""
    cell = with_perception_flags(bench_manifest(manifest, sim, scene_dir), seen)
    return without(cell, K.CONSOLE, K.policy_service(K.HUMAN))


def announcement(
    manifest: Manifest, sim: tuple[str, ...], scene_dir: Path, seen: tuple[str, ...] = ()
) -> CellInfo:
    """What the cells of this host announce."""
    names = tuple(s.name for s in manifest.services)
    return CellInfo(
        host=host_name(),
        code=code_fingerprint(),
        sim_flags=sim,
        scenes=scene_hashes(scene_dir),
        policies=tuple(n.removeprefix("policy/") for n in names if n.startswith("policy/")),
        services=names,
        perception_flags=seen,
        cpu=cpu_description(),
    )


def add_cell_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc cell`."""
    parser.add_argument(
        "--connect", type=flags.endpoint, required=True,
        help="the router of the bench to join (tcp/HOST:PORT: where its --listen or --connect is)",
    )  # fmt: skip
    parser.add_argument(
        "--cells", type=flags.positive_int, default=1, help="cells on this host (default 1)"
    )
    parser.add_argument(
        "--prefix", type=flags.name, default=None,
        help="namespace prefix, unique per host (default cell-<this host's name>)",
    )  # fmt: skip
    parser.add_argument(
        "--scenes", type=Path, default=SCENE_DIR,
        help=f"the scene folder, a copy of the bench's (default {SCENE_DIR})",
    )  # fmt: skip
    parser.add_argument(
        "--manifest", default=DEFAULT_MANIFEST,
        help=f"launch manifest of each cell (default {DEFAULT_MANIFEST})",
    )  # fmt: skip
    parser.add_argument(
        "--log-dir", type=Path, default=Path(DEFAULT_LOG_DIR),
        help=f"service logs, <DIR>/<ns>/<instance>.log (default {DEFAULT_LOG_DIR})",
    )  # fmt: skip
    parser.add_argument(
        "--ready-timeout", type=flags.positive_float, default=240.0,
        help="how long the services may take to come up [s] (default 240)",
    )  # fmt: skip
    add_variation_args(
        parser, perturb_mm=BENCH_SHIFT_M * 1000.0, perturb_deg=BENCH_YAW_DEG,
        why="; the bench's own value",
    )  # fmt: skip
    add_segmentation_arg(parser)
    add_vlm_args(parser, with_defaults=False)
    add_secure_arg(parser)


def cmd_cell(args: argparse.Namespace) -> int:
    """Run `torc cell` until SIGINT/SIGTERM: 0 after a clean stop, 1 when the cells did not
    come up or the router is not there, 2 on bad flags."""
    try:
        if not args.scenes.is_dir() or not any(args.scenes.glob("*.json")):
            raise ConfigError(f"--scenes {args.scenes} is not a folder of scene files")
        sim = sim_flags(args)
        base = with_vlm_flags(load_manifest(manifest_path(args.manifest)), vlm_flags(args))
        seen = perception_flags(args)
        manifest = cell_manifest(base, sim, args.scenes, seen)
        info = announcement(manifest, sim, args.scenes.resolve(), seen)
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    prefix = args.prefix or f"cell-{info.host}"
    namespaces = [f"{prefix}-{k}" for k in range(args.cells)]
    with stop_on_signals() as stop:
        supervisors: list[Supervisor] = []
        try:
            flags.connect(args.connect, "launcher", args.secure).close()  # before starting
            for ns in namespaces:
                sup = Supervisor(manifest, args.connect, ns, args.log_dir / ns, secure=args.secure)
                supervisors.append(sup)
                sup.start()
            print(f"[cell] starting {len(namespaces)} cell(s) {', '.join(namespaces)}", flush=True)
            for sup in supervisors:
                sup.wait_ready(args.ready_timeout, cancel=stop)
            if stop.is_set():
                return 130
            started, detail = time.monotonic(), info.to_detail()

            def health(_request: m.HealthRequest) -> m.HealthReply:
                return m.HealthReply(
                    service=K.CELL, instance=info.host, version=VERSION,
                    uptime_s=time.monotonic() - started, detail=detail,
                )  # fmt: skip

            with Bus.connect(args.connect, K.CELL, secure=args.secure) as bus:
                for ns in namespaces:
                    keys = K.Keys(ns)
                    bus.serve(keys.endpoint(K.CELL, K.HEALTH), m.HealthRequest, health, True)
                    bus.declare_alive(keys.alive(K.CELL, info.host))
                print(
                    f"[cell] {len(namespaces)} cell(s) announced on {args.connect} (code "
                    f"{info.code}, {len(info.scenes)} scenes, policies "
                    f"{', '.join(info.policies)}); Ctrl-C stops them",
                    flush=True,
                )
                stop.wait()
            return 0
        except TorcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        finally:
            for sup in supervisors:
                sup.stop()
