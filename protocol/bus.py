"""The thin Zenoh layer: typed queryables, typed calls with timeouts, pub/sub, liveliness.

Everything that must arrive (requests, replies, frames, events) goes with reliable
transport and `CongestionControl.BLOCK` on the `DATA` priority; droppable traffic
(logs) would go with `DROP` on `DATA_LOW`, so the two never share a queue
(eclipse-zenoh/zenoh #2258, #2584).

Epochs: every bus has an epoch, a random id chosen when its process starts (16 hex
digits). `serve` sends it with every reply, as the Zenoh attachment of a good reply and
as `evidence["epoch"]` of an error reply (Zenoh's error replies carry no attachment), so
no message type changes. `call_with_epoch` hands it to the caller, who can tell a
restarted service (a new epoch) from the one it talked to before.

Deadlines: every query carries its caller's time budget [s] as its Zenoh attachment (ASCII,
e.g. ``b"19.873"``), so no message type changes and no clocks need to agree across hosts.
A serving bus counts it from the query's arrival: work whose deadline has passed before a
worker takes it is refused with `RequestTimeout`, and a handler reads its own deadline with
`protocol.deadlines.deadline()` (the sim stops executing a trajectory when it passes).
Health is served by a control-plane worker of its own, so it answers while a long request
runs.

Compression: a bus made with ``compress=True`` (services' ``--compress``, for links
between hosts) sends the large arrays of its requests Zstandard-compressed, and asks for
compressed replies by adding `ACCEPT_ZSTD` to the attachment (``b"19.873 zstd"``); a
serving bus compresses a reply's large arrays only for a query that asked, so a plain
MessagePack client always gets plain arrays (`protocol.codec`, `COMPRESS_MIN_BYTES`).

Taps: `Bus.tapped` hands every call and publication one thread makes to a callback as an
`Exchange` (the bytes as they went over the wire, with their times); the executive records
episodes this way (`services.planner.recorder`).
"""

from __future__ import annotations

import contextlib
import logging
import queue
import secrets
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import zenoh

from protocol import codec
from protocol.deadlines import deadline, handling
from protocol.errors import (
    ERROR_CLASSES,
    DecodeError,
    RequestTimeout,
    ServiceUnavailable,
    TorcError,
)
from protocol.messages.common import ErrorReply
from protocol.secure import secure_client_config

log = logging.getLogger(__name__)
Req = TypeVar("Req")
Rep = TypeVar("Rep")

BLOCK = zenoh.CongestionControl.BLOCK
DATA = zenoh.Priority.DATA
RELIABLE: dict[str, Any] = {"congestion_control": BLOCK, "priority": DATA}
EPOCH = "epoch"  # the evidence key of the server's epoch in an error reply
ROUTE_RETRY_S = 0.25  # a call to a key that lost its route asks again this often [s]
# Each worker thread encodes its replies into one buffer it keeps: a large reply (an
# observation) is then written into warm memory; Zenoh copies it out before reply returns.
_reply_buffer = threading.local()
IN_FLIGHT_S = 1.0  # a query that ended unanswered after this long had reached a server [s]
ACCEPT_ZSTD = "zstd"  # the attachment token of a caller that reads compressed arrays


def _query_terms(attachment: Any) -> tuple[float, bool]:
    """(the caller's budget [s], whether it accepts compressed arrays) from a query's
    attachment; the budget is inf when absent or unreadable."""
    if attachment is None:
        return float("inf"), False
    try:
        words = attachment.to_bytes().decode("ascii").split()
        budget = float(words[0]) if words else float("inf")
    except (UnicodeDecodeError, ValueError):
        return float("inf"), False
    accepts = ACCEPT_ZSTD in words[1:]
    return (budget if budget == budget and budget >= 0 else float("inf")), accepts


def new_epoch() -> str:
    """A fresh epoch: 16 random hex digits naming one start of one process."""
    return secrets.token_hex(8)


def client_config(connect: str) -> zenoh.Config:
    """Zenoh config of a client that talks only to the router at `connect` (no scouting)."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", f'["{connect}"]')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


def router_config(listen: str) -> zenoh.Config:
    """Zenoh config of a router listening on `listen`, e.g. ``tcp/127.0.0.1:7447``."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("listen/endpoints", f'["{listen}"]')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


def open_session(cfg: zenoh.Config, what: str) -> zenoh.Session:
    """Open a Zenoh session, turning Zenoh's error into a torc error that says what to check."""
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise ServiceUnavailable(f"cannot open the {what} Zenoh session: {exc}") from exc


def error_reply(exc: BaseException, service: str, epoch: str = "") -> ErrorReply:
    """The wire form of an exception raised in a handler of the service at `epoch`."""
    stamp = {EPOCH: epoch} if epoch else {}
    if isinstance(exc, TorcError):
        evidence = {**{k: _plain(v) for k, v in exc.evidence.items()}, **stamp}
        return ErrorReply(code=exc.code, message=exc.message, evidence=evidence, service=service)
    return ErrorReply(
        code="internal",
        message=f"{type(exc).__name__}: {exc}",
        evidence=stamp,
        service=service,
    )


def _plain(value: Any) -> Any:
    """A msgpack-native rendering of an evidence value."""
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return repr(value)


def _error_type(raw: bytes) -> str:
    """The ErrorReply type name when `raw` is one; "" for Zenoh's own error texts."""
    try:
        codec.decode(raw, ErrorReply)
    except DecodeError:
        return ""
    return ErrorReply.TYPE_NAME  # type: ignore[attr-defined]


def raise_error_reply(reply: ErrorReply) -> None:
    """Raise the torc error that `reply` describes."""
    cls = ERROR_CLASSES.get(reply.code, TorcError)
    evidence = dict(reply.evidence)
    evidence["service"] = reply.service
    if cls is DecodeError:
        raise DecodeError(reply.message, **evidence)
    raise cls(reply.message, **evidence)


@dataclass(frozen=True)
class Exchange:
    """One call (request and reply) or one publication, as the bytes went over the wire.

    Attributes:
        kind: a call (a request and its reply) or a publication (one message).
        key: the key called or published on.
        request_type: type name of the request or published message.
        request: its msgpack bytes as sent.
        sent_ns: when it was sent [ns since the Unix epoch].
        reply_type: type name of the reply ("torc.ErrorReply" for an error reply); "" for a
            publication or a call that got no torc reply (timeout, nothing serving).
        reply: the reply's msgpack bytes as received (empty when none).
        replied_ns: when the reply came or the call gave up [ns since the Unix epoch].
    """

    kind: Literal["call", "publication"]
    key: str
    request_type: str
    request: bytes
    sent_ns: int
    reply_type: str = ""
    reply: bytes = b""
    replied_ns: int = 0


Tap = Callable[[Exchange], None]


@dataclass
class _Served:
    key: str
    request_type: type
    handler: Callable[[Any], Any]
    queryable: Any
    control: bool = False


class Bus:
    """One Zenoh session and the typed operations torc needs on it.

    Args:
        session: an open Zenoh session (see `connect`).
        service: name used in error replies sent from this bus.
        workers: threads that run request handlers (handlers of one bus share them).
        epoch: this process's epoch, sent with every reply (default: a fresh one).
        compress: compress the large arrays of requests and ask for compressed replies
            (see the module docstring).
    """

    def __init__(
        self,
        session: zenoh.Session,
        service: str = "client",
        workers: int = 1,
        epoch: str = "",
        compress: bool = False,
    ) -> None:
        self.session = session
        self.service = service
        self.epoch = epoch or new_epoch()
        self.compress = compress
        self._served: list[_Served] = []
        self._subscribers: list[Any] = []
        self._tokens: list[Any] = []
        self._queries: queue.Queue = queue.Queue()
        self._control: queue.Queue = queue.Queue()  # control-plane queries (health)
        self._answered: set[str] = set()  # keys that have replied on this bus
        self._closed = threading.Event()
        self._tap = threading.local()  # .fn: the tap of the thread that set one (`tapped`)
        self._workers = [
            threading.Thread(target=self._work, name=f"{service}-worker-{i}", daemon=True)
            for i in range(workers)
        ]
        self._workers.append(
            threading.Thread(
                target=self._work, args=(self._control,), name=f"{service}-control", daemon=True
            )
        )
        for w in self._workers:
            w.start()

    @classmethod
    def connect(
        cls,
        endpoint: str,
        service: str = "client",
        workers: int = 1,
        epoch: str = "",
        secure: str | None = None,
        compress: bool = False,
    ) -> Bus:
        """Open a client session to the router at `endpoint` (``tcp/HOST:PORT``).

        `secure`: a host folder of ``torc secure init``; the session then goes over mutual
        TLS and logs in with the role of `service` (`protocol.secure.role_of`).
        `compress`: see the class.
        """
        cfg = client_config(endpoint) if secure is None else secure_client_config(
            endpoint, secure, service
        )  # fmt: skip
        session = open_session(cfg, f"{service} client")
        return cls(session, service, workers, epoch, compress)

    # ------------------------------------------------------------ serving

    def serve(
        self,
        key: str,
        request_type: type[Req],
        handler: Callable[[Req], Any],
        control: bool = False,
    ) -> None:
        """Answer queries on `key`: decode `request_type`, call `handler`, reply its result.

        A decode failure or an exception in the handler becomes an `ErrorReply`; the bus
        keeps serving. Every reply carries this bus's epoch. `control` handlers (quick ones,
        like health) run on the control-plane worker, never queued behind long requests.
        """
        served = _Served(key, request_type, handler, None, control)
        todo = self._control if control else self._queries
        served.queryable = self.session.declare_queryable(
            key, lambda q: todo.put((served, q, time.monotonic())), complete=True
        )
        self._served.append(served)

    def _work(self, todo: queue.Queue | None = None) -> None:
        todo = self._queries if todo is None else todo
        while not self._closed.is_set():
            try:
                served, query, arrived = todo.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                budget_s, accepts_zstd = _query_terms(query.attachment)
                with handling(arrived + budget_s):
                    self._answer(served, query, accepts_zstd)
            finally:
                query.drop()  # sends the final-reply marker now, not at garbage collection

    def _answer(self, served: _Served, query: zenoh.Query, compressed: bool = False) -> None:
        try:
            payload = query.payload
            if payload is None:
                raise DecodeError("query carries no payload", field="<root>")
            request: Any = codec.decode(payload.to_bytes(), served.request_type)
            late_s = time.monotonic() - deadline()
            if late_s > 0:
                raise RequestTimeout(
                    f"{served.key}: the caller's deadline passed {late_s:.1f} s before a worker "
                    "took the request; not started",
                    key=served.key,
                )
            reply = served.handler(request)
            # QoS follows the query (RELIABLE); the attachment names this process's start
            buffer = getattr(_reply_buffer, "bytes", None)
            if buffer is None:
                buffer = _reply_buffer.bytes = bytearray()
            codec.encode_into(reply, buffer, codec.COMPRESS_MIN_BYTES if compressed else None)
            query.reply(served.key, buffer, attachment=self.epoch.encode())
        except Exception as exc:  # the service must survive any request
            if not isinstance(exc, TorcError):
                log.exception("handler for %s raised", served.key)
            else:
                log.warning("request on %s failed: %s", served.key, exc)
            try:
                query.reply_err(codec.encode(error_reply(exc, self.service, self.epoch)))
            except zenoh.ZError as send_exc:
                log.error("could not send the error reply on %s: %s", served.key, send_exc)

    # ------------------------------------------------------------ calling

    def call(
        self,
        key: str,
        request: Any,
        reply_type: type[Rep],
        timeout_s: float,
        route_wait_s: float | None = None,
    ) -> Rep:
        """Send `request` to the queryable on `key` and wait for its typed reply.

        Raises: as `call_with_epoch`.
        """
        return self.call_with_epoch(key, request, reply_type, timeout_s, route_wait_s)[0]

    def call_with_epoch(
        self,
        key: str,
        request: Any,
        reply_type: type[Rep],
        timeout_s: float,
        route_wait_s: float | None = None,
    ) -> tuple[Rep, str]:
        """`call`, also returning the epoch of the process that answered ("" if it sent none).

        An error reply's epoch is in the raised error's ``evidence["epoch"]``.

        A key that answered before on this bus, or whose call ended unanswered after
        `IN_FLIGHT_S` (it reached a server, then the route went), and now has no route (the
        link to its host is down, or its process is restarting) is asked again every
        `ROUTE_RETRY_S` until
        `timeout_s` is spent (or, given, `route_wait_s` after the route went); no process
        received the request meanwhile, so resending it is safe. A key that never answered
        fails at once: nothing was started to serve it.

        Raises:
            ServiceUnavailable: nothing serves `key` (not started), or the link to it was
                lost and did not come back within `timeout_s`.
            RequestTimeout: no reply within `timeout_s` [s].
            TorcError: the service answered with an error reply (its own class).
        """
        payload = codec.encode(request, codec.COMPRESS_MIN_BYTES if self.compress else None)
        tap: Tap | None = getattr(self._tap, "fn", None)
        sent_ns = time.time_ns() if tap is not None else 0
        start = time.perf_counter()
        ok, raw, stamp, no_route_s = self._get_waiting_for_route(
            key, payload, timeout_s, route_wait_s
        )
        if ok or raw:
            self._answered.add(key)
        if tap is not None:
            name = getattr(reply_type, "TYPE_NAME", "") if ok else _error_type(raw)
            self._tell(tap, Exchange(
                "call", key, type(request).TYPE_NAME, payload, sent_ns,
                name, raw if name else b"", time.time_ns(),
            ))  # fmt: skip
        if ok:
            epoch = stamp.decode("ascii", "replace") if stamp else ""
            return codec.decode(raw, reply_type), epoch
        if raw:
            try:
                err = codec.decode(raw, ErrorReply)
            except DecodeError:
                # Zenoh's own errors (e.g. its query timeout) are plain strings.
                text = raw.decode("utf-8", "replace")
                if "timeout" in text.lower():
                    raise RequestTimeout(
                        f"no reply on {key} within {timeout_s:.1f} s", key=key, detail=text
                    ) from None
                raise TorcError(f"error from {key}: {text}", key=key) from None
            raise_error_reply(err)
        elapsed = time.perf_counter() - start
        if no_route_s > 0.0:
            raise ServiceUnavailable(
                f"lost the link to {key}: it answered before, and had no route for the last "
                f"{no_route_s:.1f} s (the network to its host is down, or its process stopped)",
                key=key,
                elapsed_s=round(elapsed, 3),
            )
        if elapsed >= 0.9 * timeout_s:
            raise RequestTimeout(
                f"no reply on {key} within {timeout_s:.1f} s", key=key, elapsed_s=round(elapsed, 3)
            )
        raise ServiceUnavailable(
            f"nothing serves {key}; is the service running?",
            key=key,
            elapsed_s=round(elapsed, 3),
        )

    def _get_waiting_for_route(
        self, key: str, payload: bytes, timeout_s: float, route_wait_s: float | None = None
    ) -> tuple[bool, bytes, bytes, float]:
        """`_get`, asking again while a key that answered before has no route (see
        `call_with_epoch`); also returns for how long it had none at the end [s] (0 when a
        reply came, the query went out and timed out, or the key never answered)."""
        start = time.perf_counter()
        ok, raw, stamp = self._get(key, payload, timeout_s)
        lost = time.perf_counter()
        in_flight = lost - start > IN_FLIGHT_S  # it reached a server, then the route went
        if ok or raw or not (key in self._answered or in_flight):
            return ok, raw, stamp, 0.0
        if lost - start >= 0.9 * timeout_s:
            return ok, raw, stamp, 0.0  # it ran out of time (a timeout, not a lost route)
        end = start + timeout_s
        if route_wait_s is not None:
            end = min(end, lost + route_wait_s)
        if end - lost > ROUTE_RETRY_S:  # else no time to wait: say nothing
            log.warning(
                "no route to %s, which answered before: waiting up to %.1f s", key, end - lost
            )
        while end - time.perf_counter() > ROUTE_RETRY_S:
            time.sleep(ROUTE_RETRY_S)
            asked = time.perf_counter()
            ok, raw, stamp = self._get(key, payload, max(start + timeout_s - asked, 1e-3))
            if ok or raw or time.perf_counter() - asked > ROUTE_RETRY_S:  # routed again
                log.warning("%s has a route again after %.1f s", key, asked - lost)
                return ok, raw, stamp, 0.0
        return ok, raw, stamp, time.perf_counter() - lost

    def _get(self, key: str, payload: bytes, timeout_s: float) -> tuple[bool, bytes, bytes]:
        """(good, payload, attachment) of the first reply to a query on `key`;
        (False, b"", b"") when none came."""
        terms = f"{timeout_s:.3f} {ACCEPT_ZSTD}" if self.compress else f"{timeout_s:.3f}"
        replies = self.session.get(
            key,
            payload=payload,
            attachment=terms.encode("ascii"),  # the budget [, zstd] (see the module doc)
            timeout=timeout_s,
            target=zenoh.QueryTarget.BEST_MATCHING,
            congestion_control=BLOCK,
            priority=DATA,
        )
        for reply in replies:
            if reply.ok is not None:
                stamp = reply.ok.attachment
                return True, reply.ok.payload.to_bytes(), stamp.to_bytes() if stamp else b""
            if reply.err is not None:
                return False, reply.err.payload.to_bytes(), b""
        return False, b"", b""

    # ------------------------------------------------------------ taps

    @contextlib.contextmanager
    def tapped(self, tap: Tap) -> Iterator[None]:
        """Within the block, hand every call and publication of this thread to `tap`.

        `tap` runs in the calling thread after each exchange (a call's reply or error
        included); what `tap` itself sends is not tapped.
        """
        self._tap.fn = tap
        try:
            yield
        finally:
            self._tap.fn = None

    def _tell(self, tap: Tap, exchange: Exchange) -> None:
        self._tap.fn = None  # the tap's own calls and publications are not tapped
        try:
            tap(exchange)
        finally:
            self._tap.fn = tap

    # ------------------------------------------------------------ pub/sub

    def publish(self, key: str, msg: Any) -> None:
        """Publish a message reliably (Block congestion control) on `key`."""
        payload = codec.encode(msg)
        tap: Tap | None = getattr(self._tap, "fn", None)
        if tap is not None:
            now = time.time_ns()
            self._tell(
                tap, Exchange("publication", key, type(msg).TYPE_NAME, payload, now, replied_ns=now)
            )
        self.publish_bytes(key, payload)

    def publish_bytes(self, key: str, payload: bytes) -> None:
        """Publish already-encoded message bytes reliably on `key` (e.g. a replayed message)."""
        self.session.put(key, payload, congestion_control=BLOCK, priority=DATA)

    def subscribe(self, key: str, msg_type: type[Rep], callback: Callable[[Rep], None]) -> None:
        """Call `callback` with each decoded `msg_type` published on `key`.

        Undecodable samples are logged and skipped.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = codec.decode(sample.payload.to_bytes(), msg_type)
            except DecodeError as exc:
                log.warning("dropping a bad sample on %s: %s", sample.key_expr, exc)
                return
            try:
                callback(msg)
            except Exception:  # a subscriber callback must not kill Zenoh's thread
                log.exception("subscriber callback for %s raised", key)

        self._subscribers.append(self.session.declare_subscriber(key, on_sample))

    # ------------------------------------------------------------ liveliness

    def declare_alive(self, key: str) -> None:
        """Hold the liveliness token `key` for as long as this bus is open."""
        self._tokens.append(self.session.liveliness().declare_token(key))

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens matching `key_expr`, sorted."""
        keys = {
            str(reply.ok.key_expr)
            for reply in self.session.liveliness().get(key_expr, timeout=timeout_s)
            if reply.ok is not None
        }
        return sorted(keys)

    def wait_alive(self, key: str, timeout_s: float) -> None:
        """Block until the liveliness token `key` exists, or raise `RequestTimeout`."""
        until = time.monotonic() + timeout_s
        while time.monotonic() < until:
            if self.alive(key, timeout_s=min(1.0, timeout_s)):
                return
            time.sleep(0.05)
        raise RequestTimeout(f"{key} did not appear within {timeout_s:.1f} s", key=key)

    # ------------------------------------------------------------ lifecycle

    def close(self) -> None:
        """Undeclare everything and close the session."""
        if self._closed.is_set():
            return
        self._closed.set()
        for w in self._workers:
            w.join(timeout=2.0)
        for entity in [*self._tokens, *self._subscribers, *(s.queryable for s in self._served)]:
            with contextlib.suppress(zenoh.ZError):  # the session may already be gone
                entity.undeclare()
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
