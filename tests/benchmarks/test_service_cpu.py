"""`benchmarks.service_cpu`'s per-thread CPU reading from /proc."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest

from benchmarks.service_cpu import _settings, process_cpu_s, thread_cpu_s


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
    assert threads[str(busy.native_id)] >= 0.25
    assert threads[str(idle.native_id)] < 0.05


def test_a_process_counts_its_ended_threads_and_its_waited_for_children():
    """Ended threads and reaped children stay in the process's CPU time: the services'
    short-lived threads (the planner's recorder, the console's) are not lost."""
    before = process_cpu_s(os.getpid())
    spun, done = threading.Event(), threading.Event()
    done.set()  # the thread ends right after spinning
    worker = threading.Thread(target=_spin, args=(0.2, spun, done))
    worker.start()
    worker.join()
    child = subprocess.run(
        [sys.executable, "-c", "import time\nt = time.process_time() + 0.2\n"
         "while time.process_time() < t: pass"],
        check=True, timeout=60,
    )  # fmt: skip
    assert child.returncode == 0
    assert process_cpu_s(os.getpid()) - before >= 0.35


def test_env_settings_are_parsed_and_bad_ones_refused():
    assert _settings([]) == [{}]
    assert _settings(["A=1,B=x=y", "A=2"]) == [{"A": "1", "B": "x=y"}, {"A": "2"}]
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        _settings(["OPENBLAS_NUM_THREADS"])
