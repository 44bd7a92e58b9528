"""Client-side rate limits of one backend: requests/min, tokens/min and calls in flight.

Windows slide over the last 60 s. A call that could start only after its deadline fails
at once with `RequestTimeout` (saying which limit held it) instead of waiting in vain.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass

from protocol.errors import RequestTimeout
from services.vlm_gateway.config import RateLimits

WINDOW_S = 60.0


@dataclass
class _Slot:
    started: float
    tokens: int


class RateLimiter:
    """Admits provider calls within `limits`.

    Args:
        limits: the limits.
        clock: monotonic time source [s] (tests pass their own).
    """

    def __init__(self, limits: RateLimits, clock=time.monotonic) -> None:
        self.limits = limits
        self._clock = clock
        self._cond = threading.Condition()
        self._window: deque[_Slot] = deque()
        self._in_flight = 0

    def _wait_s(self, now: float, tokens: int) -> tuple[float, str]:
        """How long until a call of `tokens` may start, and which limit holds it."""
        while self._window and self._window[0].started <= now - WINDOW_S:
            self._window.popleft()
        lim = self.limits
        if self._in_flight >= lim.concurrency:
            return float("inf"), f"concurrency {lim.concurrency}"
        if len(self._window) >= lim.requests_per_min:
            return self._window[0].started + WINDOW_S - now, f"{lim.requests_per_min} requests/min"
        used = sum(s.tokens for s in self._window)
        if self._window and used + tokens > lim.tokens_per_min:
            # Wait until enough old calls leave the window.
            freed = 0
            for s in self._window:
                freed += s.tokens
                if used - freed + tokens <= lim.tokens_per_min:
                    return s.started + WINDOW_S - now, f"{lim.tokens_per_min} tokens/min"
        return 0.0, ""

    @contextmanager
    def slot(self, estimated_tokens: int, deadline: float) -> Iterator[_Slot]:
        """Hold one call's place; set ``slot.tokens`` to the provider's count afterwards.

        Raises:
            RequestTimeout: the call could not start before `deadline` (monotonic [s]).
        """
        with self._cond:
            while True:
                now = self._clock()
                wait, limit = self._wait_s(now, estimated_tokens)
                if wait <= 0.0:
                    break
                if now >= deadline or (wait != float("inf") and now + wait >= deadline):
                    raise RequestTimeout(
                        f"the gateway's {limit} limit would hold this request past its deadline",
                        limit=limit, wait_s=round(wait, 3) if wait != float("inf") else None,
                    )  # fmt: skip
                self._cond.wait(min(wait, deadline - now))
            slot = _Slot(now, estimated_tokens)
            self._window.append(slot)
            self._in_flight += 1
        try:
            yield slot
        finally:
            with self._cond:
                self._in_flight -= 1
                self._cond.notify_all()

    def hold_until_done(self, call: Future) -> None:
        """Count an abandoned provider call (its request gave up at the deadline) as in
        flight until it really ends: the provider still serves it."""
        with self._cond:
            self._in_flight += 1

        def release(_done: Future) -> None:
            with self._cond:
                self._in_flight -= 1
                self._cond.notify_all()

        call.add_done_callback(release)

    def usage(self) -> tuple[int, int]:
        """(requests, tokens) in the current window."""
        with self._cond:
            self._wait_s(self._clock(), 0)
            return len(self._window), sum(s.tokens for s in self._window)
