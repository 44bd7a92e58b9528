"""`torc bench --policies human`: every episode's choices come from clicks at the console.

The bench starts one cell with HUMAN and the console on the given port; this test plays
the expert over the console's HTTP API (what the page's clicks send): at each prompt it
clicks a pixel of the first candidate with a valid grasp. The run must end with every
episode recorded under the human policy, each with as many picks as clicks answered.
"""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from services.bench.records import load_records
from services.bench.runner import find_scenes
from services.launch.supervisor import REPO_ROOT
from tests.conftest import free_port

pytestmark = pytest.mark.slow
RUN_S = 600.0  # cell start and two one-pick episodes on a loaded 2-core machine [s]
MANIFEST = "\n".join(
    f'[[service]]\nname = "{name}"\nmodule = "{module}"\n'
    for name, module in (
        ("sim", "services.sim"), ("perception", "services.perception"),
        ("grasp", "services.grasp"), ("motion", "services.motion"),
        ("policy/human", "services.planner.policies.human"), ("planner", "services.planner"),
        ("console", "services.console"),
    )
)  # fmt: skip


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=10.0) as reply:
        return json.loads(reply.read())


def _post(url: str, body: dict) -> dict:
    request = urllib.request.Request(
        url, json.dumps(body).encode(), {"Content-Type": "application/json"}
    )
    with urllib.request.urlopen(request, timeout=30.0) as reply:
        return json.loads(reply.read())


def _pixel_of(base: str, prompt: dict, object_id: int) -> tuple[int, int]:
    labels = _get(base + prompt["labels"])
    dtype = np.uint16 if labels["bytes_per_px"] == 2 else np.uint8
    ids = np.frombuffer(base64.b64decode(labels["data"]), dtype)
    ys, xs = np.nonzero(ids.reshape(labels["height"], labels["width"]) == object_id)
    assert len(xs), f"object {object_id} has no pixel in the prompt's labels"
    k = len(xs) // 2
    return int(xs[k]), int(ys[k])


def test_a_human_benchmark_takes_each_choice_from_the_console(tmp_path: Path):
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    (scene,) = find_scenes(None, 1)
    shutil.copy(scene, scenes / scene.name)
    manifest = tmp_path / "human.toml"
    manifest.write_text('name = "human"\n' + MANIFEST)
    port, out = free_port(), tmp_path / "run"
    base = f"http://127.0.0.1:{port}"
    cmd = [sys.executable, "-m", "services.launch.cli", "bench", "--policies", "human",
           "--trials", "2", "--max-picks", "1", "--scenes", str(scenes), "--out", str(out),
           "--manifest", str(manifest), "--console-port", str(port)]  # fmt: skip
    log = tmp_path / "bench.log"
    with log.open("wb") as sink:
        bench = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=sink, stderr=subprocess.STDOUT)
    answered: dict[str, int] = {}  # prompt id -> the object clicked
    deadline = time.monotonic() + RUN_S
    try:
        while bench.poll() is None and time.monotonic() < deadline:
            try:
                prompt = _get(base + "/api/state")["prompt"]
            except (urllib.error.URLError, ConnectionError):
                prompt = None  # the console is not up yet
            if prompt is not None and prompt["prompt_id"] not in answered:
                chosen = prompt["candidates"][0]["object_id"]
                x, y = _pixel_of(base, prompt, chosen)
                reply = _post(base + "/api/click", {"prompt_id": prompt["prompt_id"], "x": x,
                                                    "y": y})  # fmt: skip
                assert reply == {"accepted": True, "reason": "", "object_id": chosen}, reply
                answered[prompt["prompt_id"]] = chosen
            time.sleep(0.3)
    finally:
        if bench.poll() is None:
            bench.kill()
        bench.wait()
    text = log.read_text()
    assert bench.returncode == 0, text[-3000:]
    assert f"choose each object at {base}/" in text
    records = load_records(out / "episodes.jsonl")
    assert sorted(r.trial for r in records) == [0, 1]
    assert all(r.policy == "human" for r in records)
    assert sum(r.picks for r in records) == len(answered) == 2, (answered, records)
