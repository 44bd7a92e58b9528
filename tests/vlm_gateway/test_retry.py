"""The retry loop: which failures it retries, how long it waits, and the deadline."""

from __future__ import annotations

import random
import time

import pytest

from protocol.errors import RequestTimeout, VlmProviderError, VlmQuotaExhausted
from services.vlm_gateway.config import RetryPolicy
from services.vlm_gateway.retry import Transient, backoff_s, with_retries

POLICY = RetryPolicy(max_attempts=3, base_delay_s=1.0, max_delay_s=4.0)


def test_backoff_doubles_with_jitter_and_never_undercuts_the_provider():
    """Backoff stays in [0.5, 1] x base x 2^(k-1), capped; a named delay is a floor."""
    rng = random.Random(0)
    for attempt, (lo, hi) in {1: (0.5, 1.0), 2: (1.0, 2.0), 5: (2.0, 4.0)}.items():
        assert all(lo <= backoff_s(POLICY, attempt, None, rng) <= hi for _ in range(50))
    assert all(backoff_s(POLICY, 1, 7.0, rng) >= 7.0 for _ in range(50))


def test_transient_failures_are_retried_until_attempts_run_out():
    """Three transient failures with max_attempts=3 give VlmProviderError listing them."""
    waits: list[float] = []

    def fail(_timeout_s: float) -> str:
        raise Transient("503 unavailable")

    with pytest.raises(VlmProviderError) as err:
        with_retries(fail, time.monotonic() + 100.0, POLICY, "t", sleep=waits.append)
    assert (len(err.value.evidence["failures"]), len(waits)) == (3, 2)


def test_fatal_errors_are_not_retried():
    """A TorcError from the backend passes through after one attempt."""
    calls = []

    def quota(_timeout_s: float) -> str:
        calls.append(1)
        raise VlmQuotaExhausted("daily quota")

    with pytest.raises(VlmQuotaExhausted):
        with_retries(quota, time.monotonic() + 100.0, POLICY, "t", sleep=lambda _s: None)
    assert len(calls) == 1


def test_a_delay_past_the_deadline_fails_now():
    """A retry delay that would end after the deadline raises RequestTimeout without waiting."""

    def limited(_timeout_s: float) -> str:
        raise Transient("429", retry_after_s=60.0)

    start = time.monotonic()
    with pytest.raises(RequestTimeout) as err:
        with_retries(limited, start + 2.0, POLICY, "t")
    assert time.monotonic() - start < 1.0
    assert err.value.evidence["retry_after_s"] == 60.0


def test_each_attempt_gets_the_time_left():
    """The attempt's timeout is the time to the deadline, less the reply reserve."""
    seen: list[float] = []
    with_retries(lambda t: seen.append(t) or "ok", time.monotonic() + 5.0, POLICY, "t")
    assert 4.8 < seen[0] < 5.0
