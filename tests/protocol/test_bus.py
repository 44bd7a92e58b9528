"""The Zenoh bus: typed calls, error replies, timeouts, pub/sub and liveliness."""

from __future__ import annotations

import threading
import time

import pytest

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.errors import DecodeError, NotFound, RequestTimeout, ServiceUnavailable, TorcError
from protocol.router import Router
from tests.conftest import free_port

KEY = K.Keys("t").endpoint("echo", "reset")


def _handler(req: m.ResetRequest) -> m.EpisodeInfoRequest:
    if req.scene == "missing":
        raise NotFound("no scene 'missing'", known=["demo"])
    if req.scene == "crash":
        raise ZeroDivisionError("boom")
    if req.scene == "slow":
        time.sleep(1.5)
    return m.EpisodeInfoRequest()


def _first_call(client: Bus, key: str, request: m.ResetRequest) -> None:
    """Call `key` until it answers: a server's key reaches a new client's router a moment
    after `serve` returns, and before that "nothing serves" it (a loaded machine's race)."""
    deadline = time.monotonic() + 10.0
    while True:
        try:
            client.call(key, request, m.EpisodeInfoRequest, 5.0)
            return
        except ServiceUnavailable:
            assert time.monotonic() < deadline, "the server's keys never reached the client"
            time.sleep(0.05)


@pytest.fixture
def pair(router):
    server = Bus.connect(router.endpoint, "echo")
    client = Bus.connect(router.endpoint, "client")
    server.serve(KEY, m.ResetRequest, _handler)
    server.declare_alive(K.Keys("t").alive("echo", "1"))
    client.wait_alive(K.Keys("t").alive("echo", "1"), timeout_s=5)
    yield server, client
    client.close()
    server.close()


def test_call_returns_the_typed_reply(pair):
    """A request round-trips to the handler and back as the declared reply type."""
    _, client = pair
    assert isinstance(
        client.call(KEY, m.ResetRequest(scene="a", seed=0), m.EpisodeInfoRequest, 5),
        m.EpisodeInfoRequest,
    )


def test_torc_error_crosses_as_its_own_class_with_evidence(pair):
    """A TorcError raised in the handler is re-raised at the caller with its evidence."""
    _, client = pair
    with pytest.raises(NotFound) as info:
        client.call(KEY, m.ResetRequest(scene="missing", seed=0), m.EpisodeInfoRequest, 5)
    assert info.value.evidence["known"] == ["demo"]
    assert info.value.evidence["service"] == "echo"


def test_crash_and_malformed_request_leave_the_service_running(pair):
    """A handler exception and undecodable bytes give error replies; the next call works."""
    _server, client = pair
    with pytest.raises(TorcError, match="ZeroDivisionError"):
        client.call(KEY, m.ResetRequest(scene="crash", seed=0), m.EpisodeInfoRequest, 5)
    replies = list(client.session.get(KEY, payload=b"\x93not-a-map", timeout=5))
    assert len(replies) == 1 and replies[0].err is not None
    with pytest.raises(DecodeError):
        client.call(KEY, m.HealthRequest(), m.EpisodeInfoRequest, 5)
    assert client.call(KEY, m.ResetRequest(scene="a", seed=0), m.EpisodeInfoRequest, 5)


def test_slow_handler_times_out_and_missing_service_is_unavailable(pair):
    """A slow handler raises RequestTimeout near its timeout; an unserved key is unavailable."""
    _, client = pair
    t0 = time.perf_counter()
    with pytest.raises(RequestTimeout):
        client.call(KEY, m.ResetRequest(scene="slow", seed=0), m.EpisodeInfoRequest, 0.5)
    assert time.perf_counter() - t0 < 1.4
    with pytest.raises(ServiceUnavailable):
        client.call(K.Keys("t").endpoint("nobody", "x"), m.HealthRequest(), m.HealthReply, 2)


def test_publish_subscribe_delivers_decoded_messages(pair):
    """A published message reaches a subscriber decoded; a garbage sample is skipped."""
    server, client = pair
    got: list[m.SetPolicyRequest] = []
    done = threading.Event()

    def on_msg(msg):
        got.append(msg)
        done.set()

    key = K.Keys("t").events()
    client.subscribe(key, m.SetPolicyRequest, on_msg)
    time.sleep(0.2)  # subscription propagation to the router has no completion signal
    server.session.put(key, b"garbage")
    server.publish(key, m.SetPolicyRequest(policy="oracle"))
    assert done.wait(5)
    assert [g.policy for g in got] == ["oracle"]


def test_liveliness_lists_tokens_and_forgets_closed_sessions(router):
    """Tokens are listed while the session is open and gone after it closes."""
    keys = K.Keys("t")
    a = Bus.connect(router.endpoint, "a")
    watcher = Bus.connect(router.endpoint, "w")
    a.declare_alive(keys.alive("sim", "7"))
    watcher.wait_alive(keys.alive("sim", "7"), 5)
    assert keys.parse_alive(watcher.alive(keys.alive_all())[0]) == ("sim", "7")
    a.close()
    deadline = time.monotonic() + 5
    while watcher.alive(keys.alive_all()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert watcher.alive(keys.alive_all()) == []
    watcher.close()


def test_queryable_and_subscriber_work_again_after_router_restart():
    """After the router restarts on the same port, clients reconnect: calls get answered
    and published messages reach the old subscription again."""
    port = free_port()
    router = Router(port)
    server = Bus.connect(router.endpoint, "echo")
    server.serve(KEY, m.ResetRequest, _handler)
    client = Bus.connect(router.endpoint, "client")
    got = threading.Event()
    client.subscribe(K.Keys("t").events(), m.SetPolicyRequest, lambda _msg: got.set())
    req = m.ResetRequest(scene="a", seed=0)
    assert client.call(KEY, req, m.EpisodeInfoRequest, 5)
    router.close()
    router = Router(port)
    deadline = time.monotonic() + 20
    answered = False
    while time.monotonic() < deadline and not answered:
        try:
            answered = bool(client.call(KEY, req, m.EpisodeInfoRequest, 2))
        except (ServiceUnavailable, RequestTimeout):
            time.sleep(0.2)
    while time.monotonic() < deadline and not got.is_set():
        server.publish(K.Keys("t").events(), m.SetPolicyRequest(policy="x"))
        got.wait(0.2)
    client.close()
    server.close()
    router.close()
    assert answered
    assert got.is_set()


def test_replies_carry_the_server_epoch(router):
    """A good reply returns the serving bus's epoch; an error reply carries it as evidence."""
    server = Bus.connect(router.endpoint, "echo", epoch="a1b2c3d4e5f60718")
    client = Bus.connect(router.endpoint, "client")
    server.serve(KEY, m.ResetRequest, _handler)
    server.declare_alive(K.Keys("t").alive("echo", "1"))
    client.wait_alive(K.Keys("t").alive("echo", "1"), timeout_s=5)
    reply, epoch = client.call_with_epoch(
        KEY, m.ResetRequest(scene="a", seed=0), m.EpisodeInfoRequest, 5
    )
    assert isinstance(reply, m.EpisodeInfoRequest) and epoch == "a1b2c3d4e5f60718"
    with pytest.raises(NotFound) as info:
        client.call_with_epoch(KEY, m.ResetRequest(scene="missing", seed=0), m.HealthReply, 5)
    assert info.value.evidence["epoch"] == "a1b2c3d4e5f60718"
    client.close()
    server.close()


def test_a_restarted_server_on_the_same_key_answers_from_a_new_epoch(router):
    """Two processes serving one key in turn (a crash and a restart) are told apart by
    epoch, and a bus left to choose its own epoch gets a fresh 16-hex-digit one."""
    keys = K.Keys("t")
    client = Bus.connect(router.endpoint, "client")
    epochs = []
    for instance in ("1", "2"):
        server = Bus.connect(router.endpoint, "echo")
        server.serve(KEY, m.ResetRequest, _handler)
        server.declare_alive(keys.alive("echo", instance))
        client.wait_alive(keys.alive("echo", instance), timeout_s=5)
        _, epoch = client.call_with_epoch(
            KEY, m.ResetRequest(scene="a", seed=0), m.EpisodeInfoRequest, 5
        )
        assert epoch == server.epoch
        epochs.append(epoch)
        server.close()
        deadline = time.monotonic() + 5
        while client.alive(keys.alive_all()) and time.monotonic() < deadline:
            time.sleep(0.05)  # the old queryable goes with its session's token
    client.close()
    assert epochs[0] != epochs[1]
    assert all(len(e) == 16 and int(e, 16) >= 0 for e in epochs)


def test_health_answers_while_a_long_request_holds_the_only_worker(router):
    """The service has one worker, busy for 1.5 s; health, on the control-plane worker,
    answers before the long request ends."""
    server = Bus.connect(router.endpoint, "echo", workers=1)
    client = Bus.connect(router.endpoint, "client")
    health = K.Keys("t").endpoint("echo", K.HEALTH)
    done = threading.Event()

    def slow(req: m.ResetRequest) -> m.EpisodeInfoRequest:
        if req.scene == "slow":
            time.sleep(1.5)
            done.set()
        return m.EpisodeInfoRequest()

    def healthy(_req: m.HealthRequest) -> m.HealthReply:
        return m.HealthReply(service="echo", instance="1", version="0", uptime_s=0.0, detail={})

    try:
        server.serve(health, m.HealthRequest, healthy, control=True)
        server.serve(KEY, m.ResetRequest, slow)
        # KEY, declared last on the session, answers: health's route is known too.
        _first_call(client, KEY, m.ResetRequest(scene="warm", seed=0))
        long_call = threading.Thread(
            target=client.call,
            args=(KEY, m.ResetRequest(scene="slow", seed=0), m.EpisodeInfoRequest, 5),
        )
        long_call.start()
        time.sleep(0.3)  # the long request is running
        reply = client.call(health, m.HealthRequest(), m.HealthReply, 1.0)
        assert reply.service == "echo" and not done.is_set()
        long_call.join()
    finally:
        client.close()
        server.close()


def test_a_request_whose_deadline_passed_in_the_queue_is_not_started(router):
    """The worker is busy for 1.5 s; a second request with a 0.4 s budget waits in the queue
    past its deadline: its caller times out and the handler never runs it. A handler sees its
    own deadline, counted from the query's arrival with the caller's budget."""
    from protocol.deadlines import deadline

    server = Bus.connect(router.endpoint, "echo", workers=1)
    client = Bus.connect(router.endpoint, "client")
    started: list[str] = []
    budgets: list[float] = []

    def handler(req: m.ResetRequest) -> m.EpisodeInfoRequest:
        started.append(req.scene)
        budgets.append(deadline() - time.monotonic())
        if req.scene == "slow":
            time.sleep(1.5)
        return m.EpisodeInfoRequest()

    try:
        server.serve(KEY, m.ResetRequest, handler)
        _first_call(client, KEY, m.ResetRequest(scene="warm", seed=0))
        del started[:], budgets[:]
        first = threading.Thread(
            target=client.call,
            args=(KEY, m.ResetRequest(scene="slow", seed=0), m.EpisodeInfoRequest, 5.0),
        )
        first.start()
        time.sleep(0.3)
        with pytest.raises(RequestTimeout):
            client.call(KEY, m.ResetRequest(scene="late", seed=0), m.EpisodeInfoRequest, 0.4)
        first.join()
        time.sleep(0.3)  # the worker has taken the late request off the queue by now
        assert started == ["slow"]
        assert 4.0 < budgets[0] <= 5.0
    finally:
        client.close()
        server.close()
    assert deadline() == float("inf")  # outside a handler


def test_a_call_waits_for_a_lost_route_to_come_back_within_its_deadline(router):
    """The server answered once, then its process went away; a server on the same key comes
    back 1 s later: the next call waits for it and gets the reply, instead of failing with
    "nothing serves". A key that never answered still fails at once."""
    client = Bus.connect(router.endpoint, "client")
    first = Bus.connect(router.endpoint, "echo")
    first.serve(KEY, m.ResetRequest, _handler)
    request = m.ResetRequest(scene="a", seed=0)
    second: list[Bus] = []
    back: threading.Thread | None = None
    try:
        _first_call(client, KEY, request)
        first.close()

        def come_back() -> None:
            time.sleep(1.0)
            bus = Bus.connect(router.endpoint, "echo")
            bus.serve(KEY, m.ResetRequest, _handler)
            second.append(bus)

        back = threading.Thread(target=come_back)
        back.start()
        t0 = time.monotonic()
        assert isinstance(
            client.call(KEY, request, m.EpisodeInfoRequest, 30.0), m.EpisodeInfoRequest
        )
        assert (
            0.8 < time.monotonic() - t0 < 25.0
        )  # the new server starts slowly on a loaded machine
        t0 = time.monotonic()
        with pytest.raises(ServiceUnavailable, match="nothing serves"):
            client.call(KEY + "_never", request, m.EpisodeInfoRequest, 20.0)
        assert time.monotonic() - t0 < 5.0
    finally:
        if back is not None:
            back.join()  # its bus must exist before it can be closed
        client.close()
        for bus in second:
            bus.close()


def test_a_route_that_stays_lost_ends_the_call_at_its_deadline_saying_so(router):
    client = Bus.connect(router.endpoint, "client")
    server = Bus.connect(router.endpoint, "echo")
    server.serve(KEY, m.ResetRequest, _handler)
    request = m.ResetRequest(scene="a", seed=0)
    try:
        _first_call(client, KEY, request)
        server.close()
        t0 = time.monotonic()
        with pytest.raises(ServiceUnavailable, match=r"lost the link to .* no route for the last"):
            client.call(KEY, request, m.EpisodeInfoRequest, 1.5)
        assert 1.0 < time.monotonic() - t0 < 6.0
    finally:
        client.close()


def test_a_route_wait_gives_up_on_a_lost_route_before_the_deadline(router):
    """`route_wait_s`: a caller that can run the work elsewhere (the bench, on another
    host's cell) stops waiting for a lost route long before its own long deadline."""
    client = Bus.connect(router.endpoint, "client")
    server = Bus.connect(router.endpoint, "echo")
    server.serve(KEY, m.ResetRequest, _handler)
    request = m.ResetRequest(scene="a", seed=0)
    try:
        _first_call(client, KEY, request)
        server.close()
        t0 = time.monotonic()
        with pytest.raises(ServiceUnavailable, match="lost the link to"):
            client.call(KEY, request, m.EpisodeInfoRequest, 60.0, route_wait_s=1.0)
        assert time.monotonic() - t0 < 10.0
    finally:
        client.close()


def test_a_route_lost_while_the_call_is_in_flight_is_a_lost_link(router):
    """The server goes away while it works on the call (its first on this bus): the error
    says the link was lost, not that nothing serves the key."""
    client = Bus.connect(router.endpoint, "client")
    server = Bus.connect(router.endpoint, "echo")

    def slow(request: m.ResetRequest) -> m.EpisodeInfoRequest:
        time.sleep(3.0)
        return _handler(request)

    server.serve(KEY, m.ResetRequest, slow)
    # Declared after KEY on the same session: once it answers, KEY's route is known too,
    # and KEY has still never answered on this bus.
    ping = K.Keys("t").endpoint("echo", "ping")
    server.serve(ping, m.ResetRequest, _handler)
    deadline = time.monotonic() + 10.0
    while True:
        try:
            client.call(ping, m.ResetRequest(scene="a", seed=0), m.EpisodeInfoRequest, 5.0)
            break
        except ServiceUnavailable:
            assert time.monotonic() < deadline, "the server's keys never reached the client"
            time.sleep(0.05)
    closer = threading.Timer(1.5, server.session.close)  # gone before it replies
    try:
        closer.start()
        with pytest.raises(ServiceUnavailable, match="lost the link to"):
            client.call(KEY, m.ResetRequest(scene="a", seed=0), m.EpisodeInfoRequest, 30.0,
                        route_wait_s=1.0)  # fmt: skip
    finally:
        closer.join()
        client.close()
