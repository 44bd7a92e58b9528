"""`torc demo --secure DIR` and `torc replay --secure DIR` on loopback, as a user runs them.

The demo starts its own secured router and a lean cell (one pick); the replay asks the
RANDOM policy of a secured router about a recorded choice, and plays a recorded step event
back to a viewer, logged in as the replay role.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.launch.cli import main
from services.launch.manifest import DEFAULT_MANIFEST, Manifest, lean_cell
from services.launch.secure import init
from services.launch.supervisor import REPO_ROOT, Supervisor
from services.record.mcap_file import RecordingWriter
from tests.conftest import free_port
from tests.protocol.samples import step_record

pytestmark = pytest.mark.slow
NS = "seccmd"
DEMO_S = 240.0  # the whole demo on a loaded 2-core machine [s]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """The robot-pc host folder of a one-host `torc secure init` (every login, the router)."""
    root = tmp_path_factory.mktemp("secure")
    init(root, "robot-pc")
    return root / "robot-pc"


def torc(*argv: str, timeout_s: float) -> subprocess.CompletedProcess:
    """Run ``torc ARGV`` in its own process."""
    return subprocess.run(
        [sys.executable, "-m", "services.launch.cli", *argv],
        capture_output=True, text=True, timeout=timeout_s, cwd=REPO_ROOT,
        env=dict(os.environ, MUJOCO_GL="egl"),
    )  # fmt: skip


def manifest_toml(manifest: Manifest) -> str:
    """`manifest` as a launch manifest TOML (its services have no args)."""
    entries = [
        f'[[service]]\nname = "{s.name}"\nmodule = "{s.module}"\n' for s in manifest.services
    ]
    return f'name = "{manifest.name}"\n\n' + "\n".join(entries)


def test_a_secured_demo_runs_its_episode(folder, tmp_path):
    """`torc demo --secure DIR` brings a lean cell up over TLS and runs its one pick to a
    summary and a picture; a folder that is no host folder is one error line, exit 2."""
    toml = tmp_path / "lean.toml"
    toml.write_text(manifest_toml(lean_cell("lean")))
    out = tmp_path / "out"
    run = torc(
        "demo", "--secure", str(folder), "--manifest", str(toml), "--max-picks", "1",
        "--no-console", "--ns", NS, "--out", str(out), timeout_s=DEMO_S,
    )  # fmt: skip
    assert run.returncode in (0, 1), run.stdout[-2000:] + run.stderr[-2000:]
    assert run.stdout.count("\nstep 0: ") == 1, run.stdout
    assert "[demo] SUCCESS" in run.stdout or "[demo] FAILURE: pick_budget_spent" in run.stdout
    assert (out / "step_00.png").read_bytes().startswith(b"\x89PNG")
    bad = torc("demo", "--secure", str(tmp_path), "--out", str(out), timeout_s=60.0)
    assert bad.returncode == 2
    assert bad.stderr.startswith("error: ") and "not a host folder" in bad.stderr
    assert bad.stderr.count("\n") == 1


def recording(path: Path) -> Path:
    """A recording of one RANDOM choice among objects 1 and 2, at step 0."""
    request = m.SelectRequest(
        episode_id="e", step=0, target_id=3, target_description="the mug",
        target_visible=False,
        candidates=[m.Candidate(object_id=i, name=f"o{i}", best_score=0.5, n_grasps=2,
                                pixel_count=100) for i in (1, 2)],
        visible_ids=[1, 2], blocked_by=[], seed=7,
    )  # fmt: skip
    reply = m.SelectReply(object_id=2, policy="random", rationale="uniform")
    event = m.StepEvent(episode_id="e", record=step_record(), snapshot_png=b"")
    writer = RecordingWriter(path, {"episode_id": "e", "ns": NS, "scene": "demo"})
    writer.add(m.BusRecord(
        episode_id="e", seq=0, kind="call", key=K.Keys(NS).policy_select("random"),
        request_type="torc.SelectRequest", request=codec.encode(request), sent_ns=1_000,
        reply_type="torc.SelectReply", reply=codec.encode(reply), replied_ns=2_000,
    ))  # fmt: skip
    writer.add(m.BusRecord(
        episode_id="e", seq=1, kind="publication", key=K.Keys(NS).events(),
        request_type="torc.StepEvent", request=codec.encode(event), sent_ns=3_000,
        reply_type="", reply=b"", replied_ns=3_000,
    ))  # fmt: skip
    writer.close()
    return path


def test_a_secured_replay_asks_the_policy_and_plays_back_to_a_viewer(folder, tmp_path, capsys):
    """`torc replay --help` offers --secure; with it, the replay logs in as its own role,
    gets the RANDOM policy's choice on the recorded step through the secured router, and
    plays the recorded step event back to a viewer (a console) subscribed to the events."""
    with pytest.raises(SystemExit):
        main(["replay", "--help"])
    assert "--secure DIR" in capsys.readouterr().out
    cell = Manifest(name="policy", services=(DEFAULT_MANIFEST.spec("policy/random"),))
    with Router(free_port(), secure=str(folder)) as router:
        sup = Supervisor(cell, router.endpoint, NS, tmp_path / "logs", secure=str(folder))
        sup.start()
        try:
            sup.wait_ready(120.0)
            file = recording(tmp_path / "e.mcap")
            run = torc(
                "replay", str(file), "--policy", "random",
                "--step", "0", "--connect", router.endpoint, "--ns", NS,
                "--secure", str(folder), timeout_s=60.0,
            )  # fmt: skip
            seen: list[m.StepEvent] = []
            with Bus.connect(router.endpoint, "viewer", secure=str(folder)) as viewer:
                viewer.subscribe(K.Keys(NS).events(), m.StepEvent, seen.append)
                played = torc(
                    "replay", str(file), "--speed", "100", "--connect", router.endpoint,
                    "--ns", NS, "--secure", str(folder), timeout_s=60.0,
                )  # fmt: skip
                for _ in range(50):
                    if seen:
                        break
                    time.sleep(0.1)
        finally:
            sup.stop()
    assert played.returncode == 0, played.stdout[-2000:] + played.stderr[-2000:]
    assert "[replay] published 1 step events" in played.stdout
    assert [e.episode_id for e in seen] == ["e"]
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "asked        random -> object " in run.stdout
    assert "[replay] random chose differently in " in run.stdout
