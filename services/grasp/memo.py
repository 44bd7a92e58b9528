"""A bounded, thread-safe least-recently-used memo for pure functions of a bytes key.

The grasp planner keeps two across requests: an object's shape-only candidates (top-down
and side grasps depend on its cloud and the table height alone) and IK solves (a pose
and a seed). Between two steps most objects do not move and their clouds come back bit
for bit (65 % of them over a RANDOM episode of clutter_0000), so those results are looked
up instead of recomputed; the answers are the same by construction. Both are bounded, so
a long run holds a fixed amount of memory for them.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Generic, TypeVar

V = TypeVar("V")


class Memo(Generic[V]):
    """Remembers up to `capacity` values by key, dropping the least recently used first.

    Args:
        capacity: entries kept (>= 1).
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"a memo needs a capacity >= 1, got {capacity}")
        self.capacity = capacity
        self.hits = self.misses = 0
        self._values: OrderedDict[bytes, V] = OrderedDict()
        self._lock = threading.Lock()

    def get_or_make(self, key: bytes, make: Callable[[], V]) -> V:
        """The value remembered for `key`, or `make()` (outside the lock), remembered."""
        with self._lock:
            if key in self._values:
                self._values.move_to_end(key)
                self.hits += 1
                return self._values[key]
            self.misses += 1
        value = make()
        with self._lock:
            self._values[key] = value
            self._values.move_to_end(key)
            while len(self._values) > self.capacity:
                self._values.popitem(last=False)
        return value

    def values(self) -> list[V]:
        """The remembered values, least recently used first (a snapshot)."""
        with self._lock:
            return list(self._values.values())

    def __len__(self) -> int:
        return len(self._values)
