"""`torc episode`: follows only its own episode's events and maps outcomes to exit codes."""

from __future__ import annotations

import dataclasses
import threading

import pytest

from protocol import messages as m
from protocol.errors import NotFound, TorcError
from services.launch import episode, flags
from services.launch.cli import main
from tests.protocol.samples import step_record


def result(success: bool, steps: int) -> m.EpisodeResult:
    return m.EpisodeResult(
        episode_id="", scene="demo", policy="random", success=success,
        reason="target_picked" if success else "pick_budget_spent", detail="d",
        picks=steps, drops=0,
        steps=[dataclasses.replace(step_record(), step=k) for k in range(steps)],
        total_s=1.0, disturbances=0, initial_state_hash="",
    )  # fmt: skip


class FakeBus:
    """The planner as a test double: on run_episode, publishes step events, then replies.

    Args:
        outcome: the reply (its steps become events), or the error to raise instead.
    """

    def __init__(self, outcome: m.EpisodeResult | TorcError) -> None:
        self.outcome = outcome
        self.on_event = None

    def subscribe(self, key, msg_type, callback) -> None:
        self.on_event = callback

    def call(self, key, request, reply_type, timeout_s):
        if isinstance(self.outcome, TorcError):
            raise self.outcome
        record = step_record()
        self.on_event(m.StepEvent(episode_id="someone-else", record=record, snapshot_png=b""))
        # The last event trails the reply, as Zenoh may deliver it.
        *early, last = self.outcome.steps
        for r in early:
            self.on_event(m.StepEvent(episode_id=request.episode_id, record=r, snapshot_png=b""))
        later = m.StepEvent(episode_id=request.episode_id, record=last, snapshot_png=b"")
        threading.Timer(0.1, self.on_event, args=(later,)).start()
        return self.outcome

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def test_follow_episode_passes_on_only_its_own_events_and_waits_for_the_last():
    """Events of another episode are skipped; the call returns after every step's event."""
    bus = FakeBus(result(True, 3))
    request = m.EpisodeRequest(scene="demo", policy="random", seed=0, max_picks=3, episode_id="me")
    seen: list[int] = []
    out = episode.follow_episode(
        bus, "cell0", request, lambda e: seen.append(e.record.step), threading.Event()
    )  # type: ignore[arg-type]
    assert out is not None and out.success
    assert seen == [0, 1, 2]


@pytest.mark.parametrize(
    ("outcome", "code", "says"),
    [
        (result(True, 2), 0, "[episode] SUCCESS: target_picked"),
        (result(False, 3), 1, "[episode] FAILURE: pick_budget_spent"),
        (NotFound("policy 'x' has no live service"), 2, "error: policy 'x' has no live service"),
        (TorcError("the planner crashed"), 1, "error: the planner crashed"),
    ],
)
def test_exit_code_says_success_failure_or_bad_input(monkeypatch, capsys, outcome, code, says):
    """0 when the target is retrieved, 1 on failure, 2 when the planner refuses the request."""
    monkeypatch.setattr(flags, "connect", lambda at, what, secure=None: FakeBus(outcome))
    argv = ["episode", "--scene", "demo", "--policy", "random", "--connect", "tcp/h:1"]
    assert main(argv) == code
    captured = capsys.readouterr()
    assert says in captured.out + captured.err
    if isinstance(outcome, m.EpisodeResult):
        steps = [line for line in captured.out.splitlines() if line.startswith("step ")]
        assert len(steps) == len(outcome.steps)
