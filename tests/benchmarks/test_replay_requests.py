"""benchmarks.replay_requests compares replies field by field: to 1e-9, or bit for bit."""

from __future__ import annotations

import subprocess
import sys

import msgpack
import numpy as np

from benchmarks.replay_requests import _differences, _strip
from protocol import codec
from protocol import messages as m


def _wire(q: np.ndarray, elapsed_s: float) -> dict:
    reply = m.ExecutionResult(
        held_object_id=0, in_bin_ids=[], dropped_ids=[], final_q_rad=q,
        max_tracking_error_rad=0.0, elapsed_s=elapsed_s, sim_time_s=1.0, reason="",
        disturbed_ids=[],
    )  # fmt: skip
    return _strip(msgpack.unpackb(codec.encode(reply), strict_map_key=False))


def test_a_last_bit_difference_counts_only_when_exact() -> None:
    q = np.linspace(-1.0, 1.0, 7)
    nudged = q.copy()
    nudged[3] = np.nextafter(nudged[3], 2.0)
    old, new = _wire(q, 0.1), _wire(nudged, 0.2)  # elapsed_s is a timing field: ignored
    assert _differences(old, new) == []
    assert _differences(old, new, atol=0.0) == [".final_q_rad: array differs"]
    assert _differences(old, _wire(q, 0.3), atol=0.0) == []


def test_values_beyond_the_tolerance_and_other_fields_differ() -> None:
    q = np.zeros(7)
    assert _differences(_wire(q, 0.1), _wire(q + 1e-6, 0.1)) == [".final_q_rad: array differs"]
    old, new = _wire(q, 0.1), _wire(q, 0.1)
    new["reason"] = "segment 0: stopped"
    assert _differences(old, new) == [".reason: '' -> 'segment 0: stopped'"]


def test_the_simulator_replay_refuses_repeats(tmp_path) -> None:
    """Physics replays once, in order: a repeat would run each trajectory from the wrong
    state, so `--repeats` above 1 is refused before anything runs."""
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.replay_requests", str(tmp_path),
         "--service", "sim", "--repeats", "2"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2
    assert "--service sim replays the episode's physics once" in out.stderr
