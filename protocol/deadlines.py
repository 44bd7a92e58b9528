"""The deadline of the request a thread is handling, without Zenoh: services read it here.

`protocol.bus` sets it around each handler call from the caller's budget (the query's
attachment, counted from the query's arrival); a handler that runs long (the sim executing
a trajectory) checks it and stops once its caller has given up.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

_handling = threading.local()


def deadline() -> float:
    """`time.monotonic()` deadline [s] of the request this thread is handling; inf outside a
    handler or when the caller sent no budget."""
    return getattr(_handling, "deadline", float("inf"))


@contextlib.contextmanager
def handling(until: float) -> Iterator[None]:
    """Within the block, `deadline()` on this thread is `until`."""
    _handling.deadline = until
    try:
        yield
    finally:
        _handling.deadline = float("inf")
