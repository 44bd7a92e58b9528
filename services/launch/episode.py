"""`torc episode`: one episode against a cell that is already up (e.g. after `torc up`)."""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ConfigError, DecodeError, InvalidRequest, NotFound, TorcError
from services.launch import flags
from services.launch.secure import add_secure_arg
from services.launch.up import DEFAULT_CONNECT, DEFAULT_NS, stop_on_signals
from services.record.sink import record_episode

EPISODE_TIMEOUT_S = 1800.0  # the planner's reply to run_episode [s]
LAST_EVENT_WAIT_S = 2.0  # how long the last step events may trail the reply [s]
# Error replies that mean the request itself was wrong (exit code 2, not 1).
BAD_INPUT = (ConfigError, DecodeError, InvalidRequest, NotFound)


def follow_episode(
    bus: Bus,
    ns: str,
    request: m.EpisodeRequest,
    on_step: Callable[[m.StepEvent], None],
    stop: threading.Event,
) -> m.EpisodeResult | None:
    """Run `request` through the planner of `ns`, calling `on_step` for each of its step events.

    Only the events of this episode are passed on. Returns after the events of every step
    in the result were handled (or `LAST_EVENT_WAIT_S` passed).

    Returns:
        The planner's result; None when `stop` was set first (the planner goes on alone).

    Raises:
        TorcError: the planner refused the request or could not be reached.
    """
    keys = K.Keys(ns)
    handled: list[int] = []
    seen = threading.Condition()

    def on_event(event: m.StepEvent) -> None:
        if event.episode_id != request.episode_id:
            return  # another client's episode on the same cell
        on_step(event)
        with seen:
            handled.append(event.record.step)
            seen.notify_all()

    bus.subscribe(keys.events(), m.StepEvent, on_event)
    results: list[m.EpisodeResult] = []
    errors: list[TorcError] = []

    def run() -> None:
        try:
            results.append(bus.call(
                keys.endpoint(K.PLANNER, K.PLANNER_RUN), request, m.EpisodeResult,
                EPISODE_TIMEOUT_S,
            ))  # fmt: skip
        except TorcError as exc:
            errors.append(exc)

    caller = threading.Thread(target=run, name="episode", daemon=True)
    caller.start()
    while caller.is_alive():
        if stop.wait(0.2):
            return None
    if errors:
        raise errors[0]
    result = results[0]
    with seen:
        seen.wait_for(lambda: len(handled) >= len(result.steps), LAST_EVENT_WAIT_S)
    return result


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


def summary(result: m.EpisodeResult, tag: str = "demo") -> str:
    """Episode summary: outcome, picks, drops and time (total and per step).

    Args:
        result: the planner's result.
        tag: the command that prints it (``[demo] SUCCESS: ...``).
    """
    status = "SUCCESS" if result.success else "FAILURE"
    per_step = result.total_s / max(1, len(result.steps))
    return (
        f"[{tag}] {status}: {result.reason} ({result.detail}); picks {result.picks}, "
        f"non-target drops {result.drops}, {result.total_s:.1f} s total, "
        f"{per_step:.1f} s per step"
    )


def new_episode_id(tag: str) -> str:
    """An episode id unique enough across clients of one cell."""
    return f"{tag}-{os.getpid()}-{int(time.time())}"


# ---------------------------------------------------------------- torc episode


def add_episode_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc episode`."""
    parser.add_argument("--scene", required=True, help="scene name or .json path (e.g. demo)")
    parser.add_argument(
        "--policy", required=True, type=flags.name,
        help="selection policy; its service must be running (`torc policy list`)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument(
        "--max-picks", type=flags.positive_int, default=10, help="pick budget (default 10)"
    )
    parser.add_argument(
        "--connect", type=flags.endpoint, default=DEFAULT_CONNECT,
        help=f"router of the cell (default {DEFAULT_CONNECT})",
    )  # fmt: skip
    parser.add_argument(
        "--ns", type=flags.name, default=DEFAULT_NS, help=f"cell namespace (default {DEFAULT_NS})"
    )
    parser.add_argument(
        "--record", type=Path, default=None, metavar="FILE",
        help="write every bus message of the episode to this MCAP file, for `torc replay` "
        "(default: no recording)",
    )  # fmt: skip
    add_secure_arg(parser)


def cmd_episode(args: argparse.Namespace) -> int:
    """Run one episode, print a line per step and a summary.

    Returns:
        0 when the target was retrieved, 1 when the episode failed or the cell could not be
        reached, 2 when the planner refused the request (unknown policy, bad value),
        130 when interrupted.
    """
    request = m.EpisodeRequest(
        scene=args.scene,
        policy=args.policy,
        seed=args.seed,
        max_picks=args.max_picks,
        episode_id=new_episode_id("episode"),
        record=args.record is not None,
    )
    recorded = None
    with stop_on_signals() as stop:
        try:
            with flags.connect(args.connect, "episode", args.secure) as bus:
                print(
                    f"[episode] {request.episode_id} on {args.connect} ns {args.ns!r}: "
                    f"scene {args.scene!r}, policy {args.policy!r}",
                    flush=True,
                )
                with record_episode(bus, args.ns, request, args.record) as file:
                    result = follow_episode(
                        bus, args.ns, request, lambda e: print(format_step(e.record), flush=True),
                        stop,
                    )  # fmt: skip
                    if file is not None and result is not None:
                        file.wait_last()
                recorded = file.close() if file is not None else None
        except BAD_INPUT as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except TorcError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    if recorded is not None:
        print(f"[episode] {recorded.line()}", flush=True)
    if result is None:
        print("[episode] interrupted; the planner finishes the episode on its own", flush=True)
        return 130
    print(summary(result, "episode"))
    return 0 if result.success else 1
