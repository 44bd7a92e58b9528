"""`torc replay`: play a recorded episode back onto a bus, or ask a policy about its steps.

Played back, the recording's step events go out on the events topic of the chosen cell
with their recorded timing (scaled by `--speed`), their bytes as recorded, so a console
that follows the events topic shows the episode as if it ran now. Nothing else is
republished: the recorded calls were answered then, and sending their requests again
would make the services act.

With `--policy NAME`, the recorded select requests (of `--step K`, or of every step with a
policy choice) go to the running policy service NAME instead, and its choice is printed
beside the recorded one: two policies compared on identical perception.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import TypeVar

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import ConfigError, DecodeError, NotFound, TorcError
from services.launch import flags
from services.launch.episode import BAD_INPUT, format_step
from services.launch.policy import live_policies
from services.launch.secure import add_secure_arg
from services.launch.up import DEFAULT_CONNECT, DEFAULT_NS, stop_on_signals
from services.record.mcap_file import Recorded, Recording, read_recording

T = TypeVar("T")
SELECT_TIMEOUT_S = 60.0  # the policy's reply to a replayed select request [s]
STEP_EVENT = m.StepEvent.TYPE_NAME  # type: ignore[attr-defined]
SELECT_REQUEST = m.SelectRequest.TYPE_NAME  # type: ignore[attr-defined]

EPILOG = """\
examples:
  torc replay out/ep.mcap                     its step events onto cell0, in real time
  torc replay out/ep.mcap --speed 4           four times as fast
  torc replay out/ep.mcap --policy dg_select  what dg_select would choose at each step
  torc replay out/ep.mcap --policy random --step 0
"""


def add_replay_args(parser: argparse.ArgumentParser) -> None:
    """Flags of `torc replay`."""
    parser.add_argument("file", type=Path, metavar="FILE", help="a recording (`--record`)")
    parser.add_argument(
        "--speed", type=flags.positive_float, default=1.0,
        help="playback speed factor (default 1.0, real time; 2 = twice as fast)",
    )  # fmt: skip
    parser.add_argument(
        "--policy", type=flags.name, default=None, metavar="NAME",
        help="instead of playing back, send the recorded select requests to the running "
        "policy service NAME and print its choice beside the recorded one (default: play back)",
    )  # fmt: skip
    parser.add_argument(
        "--step", type=int, default=None, metavar="K",
        help="with --policy: only step K (default: every step with a policy choice)",
    )  # fmt: skip
    parser.add_argument(
        "--connect", type=flags.endpoint, default=DEFAULT_CONNECT,
        help=f"router of the cell to replay onto (default {DEFAULT_CONNECT})",
    )  # fmt: skip
    parser.add_argument(
        "--ns", type=flags.name, default=DEFAULT_NS,
        help=f"cell namespace to replay onto (default {DEFAULT_NS})",
    )  # fmt: skip
    add_secure_arg(parser)


def describe(rec: Recording) -> str:
    """One line: which episode, how many steps and policy choices, whether it is whole."""
    info = rec.info
    steps = len(rec.of_type(STEP_EVENT, "publication"))
    asks = len(rec.of_type(SELECT_REQUEST, "request"))
    whole = "complete" if rec.complete else "INCOMPLETE (the recording stopped early)"
    return (
        f"[replay] {rec.path}: episode {info.get('episode_id')!r} (scene {info.get('scene')!r}, "
        f"policy {info.get('policy')!r}, seed {info.get('seed')}), {steps} steps, "
        f"{asks} policy choices, {len(rec.messages)} messages, {whole}"
    )


def play(bus: Bus, rec: Recording, ns: str, speed: float, stop: threading.Event) -> int:
    """Publish the step events of `rec` on the events topic of `ns`, with their recorded
    spacing divided by `speed`; returns how many went out before `stop` was set."""
    events = rec.of_type(STEP_EVENT, "publication")
    key = K.Keys(ns).events()
    t_rec0 = rec.messages[0].time_ns if rec.messages else 0
    t0 = time.monotonic()
    for sent, event in enumerate(events):
        due = t0 + (event.time_ns - t_rec0) / 1e9 / speed
        if stop.wait(max(0.0, due - time.monotonic())):
            return sent
        bus.publish_bytes(key, event.payload)
        step = codec.decode(event.payload, m.StepEvent)
        print(format_step(step.record), flush=True)
    return len(events)


def _decoded(recorded: Recorded, kind: type[T]) -> T:
    try:
        return codec.decode(recorded.payload, kind)
    except DecodeError as exc:
        raise ConfigError(
            f"a recorded {recorded.type_name} cannot be read by this build ({exc}); "
            "it was recorded by another version of torc"
        ) from None


def select_asks(rec: Recording, step: int | None) -> list[tuple[m.SelectRequest, m.SelectReply]]:
    """The recorded select requests (of `step`, or all) with their recorded replies.

    Raises:
        NotFound: `step` made no policy choice (the steps that made one are named).
    """
    asks = []
    for request in rec.of_type(SELECT_REQUEST, "request"):
        reply = rec.reply_to(request)
        if reply is None or reply.role != "reply":
            continue  # the policy did not choose then: nothing to compare with
        req = _decoded(request, m.SelectRequest)
        asks.append((req, _decoded(reply, m.SelectReply)))
    chosen = [(q, r) for q, r in asks if step is None or q.step == step]
    if not chosen:
        with_choice = sorted({q.step for q, _ in asks})
        steps = len(rec.of_type(STEP_EVENT, "publication"))
        raise NotFound(
            f"step {step} made no policy choice in {rec.path} (it has steps 0..{steps - 1}; "
            f"those with a policy choice: {', '.join(map(str, with_choice)) or 'none'}; "
            "in the others the target was picked directly)"
            if step is not None
            else f"{rec.path} holds no policy choice (the target was picked directly)",
            step=step,
        )
    return chosen


def ask(bus: Bus, ns: str, policy: str, request: m.SelectRequest) -> m.SelectReply:
    """`policy`'s choice on `request`, from its service in cell `ns`."""
    return bus.call(K.Keys(ns).policy_select(policy), request, m.SelectReply, SELECT_TIMEOUT_S)


def compare_line(request: m.SelectRequest, recorded: m.SelectReply, now: m.SelectReply) -> str:
    """Step, inputs, the recorded choice and the asked policy's, and whether they agree."""
    ids = sorted(c.object_id for c in request.candidates)
    seen = "visible" if request.target_visible else "hidden"
    same = "same choice" if now.object_id == recorded.object_id else "DIFFERENT choice"
    return (
        f"step {request.step}: {len(ids)} candidates {ids}, target {request.target_id} {seen}\n"
        f"  recorded {recorded.policy:>10} -> object {recorded.object_id} ({recorded.rationale})\n"
        f"  asked    {now.policy:>10} -> object {now.object_id} ({now.rationale}); {same}"
    )


def compare(bus: Bus, rec: Recording, ns: str, policy: str, step: int | None) -> int:
    """Ask `policy` about the recorded choices; print each beside the recorded one.

    Returns:
        How many choices differ from the recorded ones.

    Raises:
        NotFound: no such step, or `policy` has no live service in `ns`.
    """
    asks = select_asks(rec, step)
    live = live_policies(bus, ns)
    if policy not in live:
        raise NotFound(
            f"policy {policy!r} has no live service in cell {ns!r}; running: "
            f"{', '.join(sorted(live)) or 'none'} (start it, e.g. with `torc up`)",
            policy=policy,
        )
    differ = 0
    for request, recorded in asks:
        now = ask(bus, ns, policy, request)
        differ += now.object_id != recorded.object_id
        print(compare_line(request, recorded, now), flush=True)
    return differ


def cmd_replay(args: argparse.Namespace) -> int:
    """Play a recording back, or compare a policy with it.

    Returns:
        0 when done (with --policy: whatever the choices), 1 when the cell cannot be
        reached or a call failed, 2 for a bad file, step or policy, 130 when interrupted.
    """
    try:
        if args.step is not None and args.policy is None:
            raise ConfigError("--step K needs --policy NAME (the policy to ask about step K)")
        rec = read_recording(args.file)
        print(describe(rec), flush=True)
        with stop_on_signals() as stop, flags.connect(args.connect, "replay", args.secure) as bus:
            if args.policy is not None:
                differ = compare(bus, rec, args.ns, args.policy, args.step)
                print(f"[replay] {args.policy} chose differently in {differ} of the asked steps")
                return 0
            sent = play(bus, rec, args.ns, args.speed, stop)
    except BAD_INPUT as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TorcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"[replay] published {sent} step events on {K.Keys(args.ns).events()}", flush=True)
    return 130 if stop.is_set() else 0
