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
"""

from __future__ import annotations

import contextlib
import logging
import queue
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import zenoh

from protocol import codec
from protocol.errors import (
    ERROR_CLASSES,
    DecodeError,
    RequestTimeout,
    ServiceUnavailable,
    TorcError,
)
from protocol.messages.common import ErrorReply

log = logging.getLogger(__name__)
Req = TypeVar("Req")
Rep = TypeVar("Rep")

BLOCK = zenoh.CongestionControl.BLOCK
DATA = zenoh.Priority.DATA
RELIABLE: dict[str, Any] = {"congestion_control": BLOCK, "priority": DATA}
EPOCH = "epoch"  # the evidence key of the server's epoch in an error reply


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


def raise_error_reply(reply: ErrorReply) -> None:
    """Raise the torc error that `reply` describes."""
    cls = ERROR_CLASSES.get(reply.code, TorcError)
    evidence = dict(reply.evidence)
    evidence["service"] = reply.service
    if cls is DecodeError:
        raise DecodeError(reply.message, **evidence)
    raise cls(reply.message, **evidence)


@dataclass
class _Served:
    key: str
    request_type: type
    handler: Callable[[Any], Any]
    queryable: Any


class Bus:
    """One Zenoh session and the typed operations torc needs on it.

    Args:
        session: an open Zenoh session (see `connect`).
        service: name used in error replies sent from this bus.
        workers: threads that run request handlers (handlers of one bus share them).
        epoch: this process's epoch, sent with every reply (default: a fresh one).
    """

    def __init__(
        self,
        session: zenoh.Session,
        service: str = "client",
        workers: int = 1,
        epoch: str = "",
    ) -> None:
        self.session = session
        self.service = service
        self.epoch = epoch or new_epoch()
        self._served: list[_Served] = []
        self._subscribers: list[Any] = []
        self._tokens: list[Any] = []
        self._queries: queue.Queue = queue.Queue()
        self._closed = threading.Event()
        self._workers = [
            threading.Thread(target=self._work, name=f"{service}-worker-{i}", daemon=True)
            for i in range(workers)
        ]
        for w in self._workers:
            w.start()

    @classmethod
    def connect(
        cls, endpoint: str, service: str = "client", workers: int = 1, epoch: str = ""
    ) -> Bus:
        """Open a client session to the router at `endpoint` (``tcp/HOST:PORT``)."""
        session = open_session(client_config(endpoint), f"{service} client")
        return cls(session, service, workers, epoch)

    # ------------------------------------------------------------ serving

    def serve(self, key: str, request_type: type[Req], handler: Callable[[Req], Any]) -> None:
        """Answer queries on `key`: decode `request_type`, call `handler`, reply its result.

        A decode failure or an exception in the handler becomes an `ErrorReply`; the bus
        keeps serving. Every reply carries this bus's epoch.
        """
        served = _Served(key, request_type, handler, None)
        served.queryable = self.session.declare_queryable(
            key, lambda q: self._queries.put((served, q)), complete=True
        )
        self._served.append(served)

    def _work(self) -> None:
        while not self._closed.is_set():
            try:
                served, query = self._queries.get(timeout=0.2)
            except queue.Empty:
                continue
            try:
                self._answer(served, query)
            finally:
                query.drop()  # sends the final-reply marker now, not at garbage collection

    def _answer(self, served: _Served, query: zenoh.Query) -> None:
        try:
            payload = query.payload
            if payload is None:
                raise DecodeError("query carries no payload", field="<root>")
            request: Any = codec.decode(payload.to_bytes(), served.request_type)
            reply = served.handler(request)
            # QoS follows the query (RELIABLE); the attachment names this process's start
            query.reply(served.key, codec.encode(reply), attachment=self.epoch.encode())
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

    def call(self, key: str, request: Any, reply_type: type[Rep], timeout_s: float) -> Rep:
        """Send `request` to the queryable on `key` and wait for its typed reply.

        Raises: as `call_with_epoch`.
        """
        return self.call_with_epoch(key, request, reply_type, timeout_s)[0]

    def call_with_epoch(
        self, key: str, request: Any, reply_type: type[Rep], timeout_s: float
    ) -> tuple[Rep, str]:
        """`call`, also returning the epoch of the process that answered ("" if it sent none).

        An error reply's epoch is in the raised error's ``evidence["epoch"]``.

        Raises:
            ServiceUnavailable: nothing serves `key` (not started or crashed).
            RequestTimeout: no reply within `timeout_s` [s].
            TorcError: the service answered with an error reply (its own class).
        """
        start = time.perf_counter()
        replies = self.session.get(
            key,
            payload=codec.encode(request),
            timeout=timeout_s,
            target=zenoh.QueryTarget.BEST_MATCHING,
            congestion_control=BLOCK,
            priority=DATA,
        )
        for reply in replies:
            if reply.ok is not None:
                stamp = reply.ok.attachment
                epoch = stamp.to_bytes().decode("ascii", "replace") if stamp else ""
                return codec.decode(reply.ok.payload.to_bytes(), reply_type), epoch
            if reply.err is None:
                continue
            raw = reply.err.payload.to_bytes()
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
        if elapsed >= 0.9 * timeout_s:
            raise RequestTimeout(
                f"no reply on {key} within {timeout_s:.1f} s", key=key, elapsed_s=round(elapsed, 3)
            )
        raise ServiceUnavailable(
            f"nothing serves {key}; is the service running?",
            key=key,
            elapsed_s=round(elapsed, 3),
        )

    # ------------------------------------------------------------ pub/sub

    def publish(self, key: str, msg: Any) -> None:
        """Publish a message reliably (Block congestion control) on `key`."""
        self.session.put(key, codec.encode(msg), congestion_control=BLOCK, priority=DATA)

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
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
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
