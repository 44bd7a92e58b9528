"""The bounded LRU memo of the grasp planner."""

from __future__ import annotations

import pytest

from services.grasp.memo import Memo


def test_memo_makes_once_per_key_and_drops_the_least_recently_used() -> None:
    made: list[bytes] = []

    def make(key: bytes):
        return lambda: made.append(key) or key.upper()

    memo: Memo[bytes] = Memo(2)
    assert memo.get_or_make(b"a", make(b"a")) == b"A"
    assert memo.get_or_make(b"b", make(b"b")) == b"B"
    assert memo.get_or_make(b"a", make(b"a")) == b"A"  # a is now the most recent
    memo.get_or_make(b"c", make(b"c"))  # drops b
    assert len(memo) == 2
    memo.get_or_make(b"a", make(b"a"))
    memo.get_or_make(b"b", make(b"b"))  # made again
    assert made == [b"a", b"b", b"c", b"b"]
    assert (memo.hits, memo.misses) == (2, 4)


def test_memo_refuses_no_capacity() -> None:
    with pytest.raises(ValueError):
        Memo(0)
