"""The rate limiter: requests/min, tokens/min and concurrency, against a test clock."""

from __future__ import annotations

import time
from concurrent.futures import Future

import pytest

from protocol.errors import RequestTimeout
from services.vlm_gateway.config import RateLimits
from services.vlm_gateway.limiter import RateLimiter


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_requests_per_minute_hold_the_next_call():
    """With 2 requests/min, a third call within the minute fails if its deadline comes first,
    and passes once the first call leaves the window."""
    clock = Clock()
    limiter = RateLimiter(
        RateLimits(requests_per_min=2, tokens_per_min=10**6, concurrency=5), clock
    )
    for _ in range(2):
        with limiter.slot(10, deadline=clock.t + 1.0):
            pass
    with pytest.raises(RequestTimeout) as err, limiter.slot(10, deadline=clock.t + 30.0):
        pass
    assert err.value.evidence["limit"] == "2 requests/min"
    clock.t += 60.0
    with limiter.slot(10, deadline=clock.t + 1.0):
        pass


def test_tokens_per_minute_count_the_providers_numbers():
    """The provider's token count replaces the estimate and holds later calls."""
    clock = Clock()
    limiter = RateLimiter(
        RateLimits(requests_per_min=100, tokens_per_min=1000, concurrency=5), clock
    )
    with limiter.slot(10, deadline=clock.t + 1.0) as slot:
        slot.tokens = 990
    assert limiter.usage() == (1, 990)
    with pytest.raises(RequestTimeout) as err, limiter.slot(20, deadline=clock.t + 5.0):
        pass
    assert err.value.evidence["limit"] == "1000 tokens/min"


def test_concurrency_waits_until_its_deadline():
    """With concurrency 1, a second call while one is in flight fails at its deadline."""
    limiter = RateLimiter(RateLimits(requests_per_min=100, tokens_per_min=10**6, concurrency=1))

    with limiter.slot(1, deadline=time.monotonic() + 5.0):
        start = time.monotonic()
        with pytest.raises(RequestTimeout) as err, limiter.slot(1, deadline=start + 0.2):
            pass
        assert time.monotonic() - start >= 0.2
    assert err.value.evidence["limit"] == "concurrency 1"


def test_an_abandoned_call_counts_as_in_flight_until_it_ends():
    """A request that gave up at its deadline leaves its provider call running: with
    concurrency 1 no other call starts until that call really ends."""
    limiter = RateLimiter(RateLimits(requests_per_min=100, tokens_per_min=10**6, concurrency=1))
    still_running: Future = Future()
    limiter.hold_until_done(still_running)
    with pytest.raises(RequestTimeout) as err, limiter.slot(1, deadline=time.monotonic() + 0.1):
        pass
    assert err.value.evidence["limit"] == "concurrency 1"
    still_running.set_result(None)
    with limiter.slot(1, deadline=time.monotonic() + 0.1):
        pass
