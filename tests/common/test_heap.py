"""Freed heap memory goes back to the system after each request."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.common import heap


def _anon_kb() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("RssAnon:"):
            return int(line.split()[1])
    raise AssertionError("no RssAnon in /proc/self/status")


def test_release_returns_freed_medium_blocks_to_the_system():
    """Medium blocks (under glibc's mmap threshold) stay resident when freed, until trimmed."""
    assert heap.release()  # glibc here
    before = _anon_kb()
    blocks = [bytearray(100_000) for _ in range(1000)]  # ~100 MB in 100 kB heap chunks
    keep = blocks[-1]  # one live block at the top of the heap: a plain free cannot shrink it
    del blocks
    held = _anon_kb()
    heap.release()
    after = _anon_kb()
    assert held - before > 50_000, (before, held)
    assert after - before < 0.5 * (held - before), (before, held, after)
    assert len(keep) == 100_000


def test_releasing_runs_the_handler_and_releases_also_when_it_raises(monkeypatch):
    calls: list[str] = []
    monkeypatch.setattr(heap, "release", lambda: calls.append("release") or True)

    def handler(request: int) -> int:
        calls.append("handler")
        if request < 0:
            raise ValueError("negative")
        return request * 2

    wrapped = heap.releasing(handler)
    assert wrapped(3) == 6
    with pytest.raises(ValueError, match="negative"):
        wrapped(-1)
    assert calls == ["handler", "release", "handler", "release"]
