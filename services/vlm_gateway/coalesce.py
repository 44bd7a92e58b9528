"""One provider call for identical requests in flight at the same time.

The first request of a key (the leader) runs the call; requests of the same key that arrive
before it finishes wait for its outcome, the answer or the error, instead of calling again.
A waiting request still ends by its own deadline.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Generic, TypeVar

from protocol.errors import RequestTimeout

T = TypeVar("T")


class Coalescer(Generic[T]):
    """Runs at most one `produce` per key at a time."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._flights: dict[str, Future[T]] = {}

    def run(self, key: str, produce: Callable[[], T], wait_s: float) -> tuple[T, bool]:
        """`produce()`'s result for `key` and whether it came from another request's call.

        Args:
            key: the request's cache key.
            produce: the provider call (run only by the leader).
            wait_s: how long a follower waits for the leader [s].

        Raises:
            RequestTimeout: a follower's wait ran out.
            Exception: whatever `produce` raised, for the leader and its followers.
        """
        with self._lock:
            flight = self._flights.get(key)
            leader = flight is None
            if flight is None:
                flight = self._flights[key] = Future()
        if not leader:
            try:
                return flight.result(timeout=max(wait_s, 0.0)), True
            except FutureTimeout:
                raise RequestTimeout(
                    "an identical request is still waiting for the provider past this "
                    "request's deadline", key=key,
                ) from None  # fmt: skip
        try:
            result = produce()
        except BaseException as exc:
            flight.set_exception(exc)
            raise
        else:
            flight.set_result(result)
            return result, False
        finally:
            with self._lock:
                del self._flights[key]

    def in_flight(self) -> int:
        """Keys with a call running."""
        with self._lock:
            return len(self._flights)
