"""The executive's side of recording: every bus message of one episode, as `BusRecord`s.

For an `EpisodeRequest` with `record` set, the executive runs the episode while the bus
hands each call and publication of the episode's thread to an `EpisodeRecorder`
(`Bus.tapped`). The recorder publishes each one on the record topic (`Keys.record`) with
its bytes as they went over the wire (no second encoding of a payload), numbered in order;
its last record is the `run_episode` call itself (request and result). A recorder that
subscribed before it sent the request (`services.record.sink`) writes them to a file.

Publishing runs in a thread of its own: the episode's thread only queues the exchange
(references to bytes that exist anyway), so a step never waits for a recording to travel.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.bus import Exchange
from protocol.errors import InvalidRequest, TorcError

log = logging.getLogger(__name__)


class EpisodeRecorder:
    """Publishes the exchanges of one episode on the record topic.

    Args:
        client: the executive's bus; it must offer `tapped` (`protocol.bus.Bus` does).
        keys: the cell's keys.
        request: the episode's request.

    Raises:
        InvalidRequest: `client` cannot tap its exchanges (e.g. a `LocalCell`).
    """

    def __init__(self, client: Any, keys: K.Keys, request: m.EpisodeRequest) -> None:
        tapped: Callable[..., contextlib.AbstractContextManager[None]] | None = getattr(
            client, "tapped", None
        )
        if tapped is None:
            raise InvalidRequest(
                f"this executive's client ({type(client).__name__}) cannot record an episode; "
                "recording needs the Zenoh bus",
                episode_id=request.episode_id,
            )
        self._tapped = tapped
        self.client = client
        self.key = keys.record()
        self.run_key = keys.endpoint(K.PLANNER, K.PLANNER_RUN)
        self.request = request
        self.started_ns = 0
        self._queue: queue.Queue[tuple[Exchange, bool] | None] = queue.Queue()

    @contextlib.contextmanager
    def tapping(self) -> Iterator[None]:
        """Publish every call and publication of this thread within the block (and what
        `finish` adds); the records still queued at its end go out after it."""
        self.started_ns = time.time_ns()
        sender = threading.Thread(target=self._send, name="recorder", daemon=True)
        sender.start()
        try:
            with self._tapped(lambda ex: self._queue.put((ex, False))):
                yield
        finally:
            self._queue.put(None)

    def _send(self) -> None:
        seq = 0
        while (item := self._queue.get()) is not None:
            ex, last = item
            record = m.BusRecord(
                episode_id=self.request.episode_id, seq=seq, kind=ex.kind, key=ex.key,
                request_type=ex.request_type, request=ex.request, sent_ns=ex.sent_ns,
                reply_type=ex.reply_type, reply=ex.reply, replied_ns=ex.replied_ns, last=last,
            )  # fmt: skip
            seq += 1
            try:
                self.client.publish(self.key, record)
            except TorcError as exc:  # the recorder sees a gap in the sequence
                log.warning("could not publish record %d of %s: %s", seq - 1, record.key, exc)

    def finish(self, result: m.EpisodeResult) -> None:
        """Queue the last record: the `run_episode` call, from `tapping`'s start to now
        (call it within `tapping`)."""
        self._queue.put(
            (
                Exchange(
                    kind="call",
                    key=self.run_key,
                    request_type=m.EpisodeRequest.TYPE_NAME,  # type: ignore[attr-defined]
                    request=codec.encode(self.request),
                    sent_ns=self.started_ns,
                    reply_type=m.EpisodeResult.TYPE_NAME,  # type: ignore[attr-defined]
                    reply=codec.encode(result),
                    replied_ns=time.time_ns(),
                ),
                True,
            )
        )
