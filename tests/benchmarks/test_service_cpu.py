"""`benchmarks.service_cpu`'s per-thread CPU reading from /proc."""

from __future__ import annotations

import os
import threading
import time

from benchmarks.service_cpu import thread_cpu_s


def _spin(seconds: float, spun: threading.Event, done: threading.Event) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass
    spun.set()
    done.wait(10.0)  # alive, and idle, while it is read


def test_a_busy_thread_shows_its_cpu_time_and_an_idle_one_none():
    """A thread that spun 0.3 s of CPU is read as such; a waiting one near 0."""
    spun, done = threading.Event(), threading.Event()
    busy = threading.Thread(target=_spin, args=(0.3, spun, done), name="busy")
    idle = threading.Thread(target=done.wait, args=(10.0,), name="idle")
    idle.start()
    busy.start()
    assert spun.wait(10.0)
    threads = thread_cpu_s(os.getpid())
    done.set()
    busy.join()
    idle.join()
    by_tid = {key.split()[0]: cpu for key, cpu in threads.items()}  # keys "<tid> <name>"
    assert by_tid[str(busy.native_id)] >= 0.25
    assert by_tid[str(idle.native_id)] < 0.05
