"""The gateway's one retry loop: exponential backoff with jitter, the provider's own retry
delay honoured, and never past the request's deadline.

A backend raises `Transient` for what a later attempt may cure (429, 5xx, timeouts,
dropped connections) and a `TorcError` for what it cannot (a refused request, a spent
daily quota); the loop retries only the first.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from typing import TypeVar

from protocol.errors import RequestTimeout, VlmProviderError
from services.vlm_gateway.config import RetryPolicy

T = TypeVar("T")

REPLY_RESERVE_S = 0.05  # kept back from each deadline to encode and send the reply [s]
# Attempts run here so that a call the SDK's own timeout does not stop in time (its
# timeouts bound each connect/read, not the whole call) still ends at the deadline for the
# caller; the abandoned attempt finishes in the background and is discarded.
_ATTEMPTS = ThreadPoolExecutor(max_workers=32, thread_name_prefix="vlm-attempt")


class Transient(Exception):
    """A provider failure that a later attempt may not meet.

    Args:
        message: what happened (status, provider message).
        retry_after_s: the delay the provider asked for [s], None when it named none.
    """

    def __init__(self, message: str, retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


def backoff_s(policy: RetryPolicy, attempt: int, retry_after_s: float | None, rng: random.Random):
    """Wait before attempt `attempt + 1` [s]: the provider's delay when it gave one (never
    less), else ``base * 2**(attempt-1)`` capped at `max_delay_s`, times a jitter in [0.5, 1]."""
    exp = min(policy.max_delay_s, policy.base_delay_s * 2.0 ** (attempt - 1))
    jittered = exp * rng.uniform(0.5, 1.0)
    if retry_after_s is not None:
        return max(retry_after_s, 0.0) + 0.1 * jittered  # a little spread, never early
    return jittered


def _bounded(
    call: Callable[[float], T], left: float, abandoned: Callable[[Future], None] | None
) -> T:
    """`call(left)`, abandoned with a `Transient` timeout if it runs past `left` [s];
    `abandoned` gets the still running call (the rate limiter keeps counting it)."""
    attempt = _ATTEMPTS.submit(call, left)
    try:
        return attempt.result(timeout=left)
    except FutureTimeout:
        if abandoned is not None:
            abandoned(attempt)
        raise Transient(f"no answer within {left:.2f} s") from None


def with_retries(
    call: Callable[[float], T],
    deadline: float,
    policy: RetryPolicy,
    what: str,
    rng: random.Random | None = None,
    sleep: Callable[[float], None] = time.sleep,
    abandoned: Callable[[Future], None] | None = None,
) -> T:
    """`call(timeout_s)` until it returns, retrying `Transient` failures.

    Args:
        call: one provider attempt; gets the time it may take [s].
        deadline: `time.monotonic()` by which an answer or an error must be ready.
        policy: attempts and backoff.
        what: names the call in errors ("gemini gemini-robotics-er-1.5-preview").
        rng: jitter source.
        sleep: how to wait (tests pass a recorder).
        abandoned: told of an attempt given up at its time limit but still running.

    Raises:
        RequestTimeout: the deadline leaves no time for the next attempt or its wait.
        VlmProviderError: every attempt failed transiently.
    """
    rng = rng or random.Random()
    failures: list[str] = []
    for attempt in range(1, policy.max_attempts + 1):
        left = deadline - REPLY_RESERVE_S - time.monotonic()
        if left <= 0.0:
            raise RequestTimeout(
                f"{what}: the request's deadline passed before attempt {attempt}",
                attempts=attempt - 1, failures=failures,
            )  # fmt: skip
        try:
            return _bounded(call, left, abandoned)
        except Transient as exc:
            failures.append(str(exc))
            if attempt == policy.max_attempts:
                break
            wait = backoff_s(policy, attempt, exc.retry_after_s, rng)
            left = deadline - REPLY_RESERVE_S - time.monotonic()
            if wait >= left:
                raise RequestTimeout(
                    f"{what}: {exc}; the next attempt would start after {wait:.1f} s but the "
                    f"deadline leaves {max(left, 0.0):.1f} s",
                    attempts=attempt, failures=failures, retry_after_s=exc.retry_after_s,
                ) from None  # fmt: skip
            sleep(wait)
    raise VlmProviderError(
        f"{what}: {policy.max_attempts} attempt(s) failed; last: {failures[-1]}",
        attempts=policy.max_attempts, failures=failures,
    )  # fmt: skip
