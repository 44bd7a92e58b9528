"""The `torc demo` command as a user runs it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.conftest import free_port

pytestmark = pytest.mark.slow


def test_demo_succeeds_and_writes_a_picture_per_step(tmp_path):
    """`torc demo` exits 0, prints every step and a SUCCESS summary, and writes step PNGs;
    it says where its console is (on a free port: another torc may hold the default)."""
    env = dict(os.environ, MUJOCO_GL="egl")
    port = free_port()
    proc = subprocess.run(
        [sys.executable, "-m", "services.launch.cli", "demo", "--out", str(tmp_path),
         "--console-port", str(port)],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    steps = [line for line in proc.stdout.splitlines() if line.startswith("step ")]
    assert "[demo] SUCCESS: target_picked" in proc.stdout
    assert f"http://127.0.0.1:{port}/" in proc.stdout + proc.stderr
    assert len(steps) >= 3 and "picked_target" in steps[-1]
    pictures = sorted(p.name for p in tmp_path.glob("step_*.png"))
    assert pictures == [f"step_{k:02d}.png" for k in range(len(steps))]
    assert all((tmp_path / p).read_bytes().startswith(b"\x89PNG") for p in pictures)
