"""The bus tap (`Bus.tapped`) and the executive's `EpisodeRecorder` over a real router."""

from __future__ import annotations

import threading

import pytest

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus, Exchange
from protocol.errors import InvalidRequest, NotFound, ServiceUnavailable
from services.planner.recorder import EpisodeRecorder

KEYS = K.Keys("tap")
RESET = KEYS.endpoint("sim", "reset")


def _reset(req: m.ResetRequest) -> m.EpisodeInfoRequest:
    if req.scene == "missing":
        raise NotFound("no scene 'missing'")
    return m.EpisodeInfoRequest()


@pytest.fixture
def pair(router):
    server = Bus.connect(router.endpoint, "sim")
    client = Bus.connect(router.endpoint, "planner")
    server.serve(RESET, m.ResetRequest, _reset)
    server.declare_alive(KEYS.alive("sim", "1"))
    client.wait_alive(KEYS.alive("sim", "1"), timeout_s=5)
    yield server, client
    client.close()
    server.close()


def test_tap_sees_each_exchange_of_its_thread_with_the_wire_bytes(pair):
    """A good reply, an error reply, a call nothing answers and a publication reach the tap
    with their exact bytes and ordered times; other threads' calls and the tap's own
    publications do not."""
    _, client = pair
    seen: list[Exchange] = []

    def tap(ex: Exchange) -> None:
        seen.append(ex)
        client.publish(KEYS.record(), m.SetPolicyRequest(policy="x"))  # not tapped again

    request = m.ResetRequest(scene="demo", seed=1)
    with client.tapped(tap):
        client.call(RESET, request, m.EpisodeInfoRequest, 5)
        with pytest.raises(NotFound):
            client.call(RESET, m.ResetRequest(scene="missing", seed=0), m.EpisodeInfoRequest, 5)
        with pytest.raises(ServiceUnavailable):
            client.call(KEYS.endpoint("nobody", "x"), request, m.EpisodeInfoRequest, 1)
        other = threading.Thread(
            target=lambda: client.call(RESET, request, m.EpisodeInfoRequest, 5)
        )
        other.start()
        other.join()
        client.publish(KEYS.events(), m.SetPolicyRequest(policy="random"))
    client.call(RESET, request, m.EpisodeInfoRequest, 5)  # after the block: not tapped
    assert [(e.kind, e.key, e.request_type, e.reply_type) for e in seen] == [
        ("call", RESET, "torc.ResetRequest", "torc.EpisodeInfoRequest"),
        ("call", RESET, "torc.ResetRequest", "torc.ErrorReply"),
        ("call", KEYS.endpoint("nobody", "x"), "torc.ResetRequest", ""),
        ("publication", KEYS.events(), "torc.SetPolicyRequest", ""),
    ]
    assert seen[0].request == codec.encode(request)
    assert seen[0].reply == codec.encode(m.EpisodeInfoRequest())
    assert codec.decode(seen[1].reply, m.ErrorReply).code == "not_found"
    assert seen[2].reply == b""
    assert all(e.sent_ns <= e.replied_ns for e in seen)
    assert [e.sent_ns for e in seen] == sorted(e.sent_ns for e in seen)


def test_recorder_publishes_numbered_records_and_the_episode_call_last(pair):
    """Each tapped exchange goes out as a BusRecord in order; `finish` adds the run_episode
    call (request and result) marked last."""
    _, client = pair
    got: list[m.BusRecord] = []
    done = threading.Event()

    def on_record(record: m.BusRecord) -> None:
        got.append(record)
        if record.last:
            done.set()

    client.subscribe(KEYS.record(), m.BusRecord, on_record)
    request = m.EpisodeRequest(scene="demo", policy="random", seed=0, max_picks=1,
                               episode_id="ep", record=True)  # fmt: skip
    recorder = EpisodeRecorder(client, KEYS, request)
    result = m.EpisodeResult(
        episode_id="ep", scene="demo", policy="random", success=False, reason="stopped",
        detail="", picks=0, drops=0, steps=[], total_s=0.1, disturbances=0,
        initial_state_hash="",
    )  # fmt: skip
    with recorder.tapping():
        client.call(RESET, m.ResetRequest(scene="demo", seed=0), m.EpisodeInfoRequest, 5)
        client.publish(KEYS.events(), m.SetPolicyRequest(policy="random"))
        recorder.finish(result)
    assert done.wait(5.0)
    assert [(r.seq, r.kind, r.key, r.last) for r in got] == [
        (0, "call", RESET, False),
        (1, "publication", KEYS.events(), False),
        (2, "call", KEYS.endpoint(K.PLANNER, K.PLANNER_RUN), True),
    ]
    assert {r.episode_id for r in got} == {"ep"}
    assert codec.decode(got[2].request, m.EpisodeRequest) == request
    assert codec.decode(got[2].reply, m.EpisodeResult) == result
    assert got[2].sent_ns <= got[0].sent_ns


def test_recorder_refuses_a_client_that_cannot_tap():
    """An executive on a client without `tapped` (a LocalCell) refuses to record."""

    class NoTap:
        """Test double: a client with no tap."""

    request = m.EpisodeRequest(scene="demo", policy="random", seed=0, max_picks=1,
                               episode_id="ep", record=True)  # fmt: skip
    with pytest.raises(InvalidRequest, match="cannot record"):
        EpisodeRecorder(NoTap(), KEYS, request)
