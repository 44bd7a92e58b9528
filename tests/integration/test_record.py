"""`torc episode --record` and `torc replay` against a running cell, as a user runs them."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.launch.manifest import Manifest, ServiceSpec, lean_cell
from services.launch.supervisor import REPO_ROOT, Supervisor
from services.record.mcap_file import read_recording
from tests.conftest import free_port

pytestmark = pytest.mark.slow
NS = "rectest"
REPLAY_NS = "replaytest"  # replays go to another cell, away from the live events
CONSOLE_NS = "replayconsole"  # a console alone in a cell of its own, fed only by a replay
CHROMIUM = Path("/usr/bin/chromium")
SHOTS = REPO_ROOT / "out" / "console"

MANIFEST = lean_cell("record", planner_args=("--policy", "random"))


@pytest.fixture(scope="module")
def endpoint(tmp_path_factory):
    """A router and the cell's services, all up; yields the router's endpoint."""
    router = Router(free_port())
    sup = Supervisor(MANIFEST, router.endpoint, NS, tmp_path_factory.mktemp("logs"))
    sup.start()
    try:
        sup.wait_ready(180.0)
        yield router.endpoint
    finally:
        sup.stop()
        router.close()


def torc(endpoint: str, *argv: str, ns: str = NS, timeout_s: float = 60.0):
    """Run ``torc ARGV --connect ENDPOINT --ns NS`` in its own process."""
    return subprocess.run(
        [sys.executable, "-m", "services.launch.cli", *argv, "--connect", endpoint, "--ns", ns],
        capture_output=True, text=True, timeout=timeout_s, cwd=REPO_ROOT,
        env=dict(os.environ, MUJOCO_GL="egl"),
    )  # fmt: skip


@pytest.fixture(scope="module")
def recorded(endpoint, tmp_path_factory) -> tuple[Path, str]:
    """A RANDOM episode on the demo scene recorded with `torc episode --record`: its file
    and what the command printed."""
    path = tmp_path_factory.mktemp("rec") / "demo.mcap"
    run = torc(
        endpoint, "episode", "--scene", "demo", "--policy", "random", "--seed", "3",
        "--max-picks", "2", "--record", str(path), timeout_s=600.0,
    )  # fmt: skip
    assert run.returncode in (0, 1), run.stderr
    assert "recorded " in run.stdout and str(path) in run.stdout, run.stdout
    return path, run.stdout


def test_the_file_holds_every_call_and_step_event_of_the_episode_in_order(recorded):
    """The recording begins with the EpisodeRequest and ends with the EpisodeResult; it
    holds the reset, each step's observe, perceive, grasp plan, select, pick and execute
    with their replies, and the step events in step order, the same steps the command
    printed."""
    path, stdout = recorded
    rec = read_recording(path)
    assert rec.complete and rec.info["policy"] == "random" and rec.info["seed"] == "3"
    first, last = rec.messages[0], rec.messages[-1]
    assert (first.type_name, last.type_name) == ("torc.EpisodeRequest", "torc.EpisodeResult")
    result = codec.decode(last.payload, m.EpisodeResult)
    keys = K.Keys(NS)
    calls = [r.key for r in rec.messages if r.role == "request"]
    assert calls[1] == keys.endpoint(K.SIM, K.SIM_RESET)
    for service, endpoint in [
        (K.SIM, K.SIM_OBSERVE), (K.PERCEPTION, K.PERCEIVE), (K.GRASP, K.GRASP_PLAN),
        (K.MOTION, K.MOTION_PICK), (K.SIM, K.SIM_EXECUTE),
    ]:  # fmt: skip
        assert calls.count(keys.endpoint(service, endpoint)) >= len(result.steps)
    events = [codec.decode(r.payload, m.StepEvent) for r in rec.of_type("torc.StepEvent")]
    assert [e.record for e in events] == result.steps
    printed = [line for line in stdout.splitlines() if line.startswith("step ")]
    assert len(printed) == len(events) >= 1
    selects = rec.of_type("torc.SelectRequest", "request")
    assert selects, "the demo's target starts hidden: RANDOM must have chosen at step 0"
    steps = [codec.decode(s.payload, m.SelectRequest).step for s in selects]
    assert steps == sorted(steps) and steps[0] == 0
    for request in selects:
        reply = rec.reply_to(request)
        assert reply is not None and reply.type_name == "torc.SelectReply"
        assert request.time_ns <= reply.time_ns
    times = [r.time_ns for r in rec.messages]
    assert times == sorted(times)


def test_replay_asks_a_policy_about_a_recorded_step_and_gets_the_recorded_choice(
    endpoint, recorded
):
    """RANDOM is seeded from the request, so asked again on step 0 it chooses as it did;
    a step without a choice, a dead policy and a foreign file are one-line errors."""
    path, _ = recorded
    rec = read_recording(path)
    chosen = codec.decode(rec.reply_to(rec.of_type("torc.SelectRequest")[0]).payload,  # type: ignore[union-attr]
                          m.SelectReply).object_id  # fmt: skip
    run = torc(endpoint, "replay", str(path), "--policy", "random", "--step", "0")
    assert run.returncode == 0, run.stderr
    assert f"recorded     random -> object {chosen} " in run.stdout
    assert f"asked        random -> object {chosen} " in run.stdout
    assert "same choice" in run.stdout and "chose differently in 0 of" in run.stdout

    no_step = torc(endpoint, "replay", str(path), "--policy", "random", "--step", "99")
    assert no_step.returncode == 2 and "step 99 made no policy choice" in no_step.stderr
    dead = torc(endpoint, "replay", str(path), "--policy", "dg_select", "--step", "0")
    assert dead.returncode == 2 and "'dg_select' has no live service" in dead.stderr
    foreign = torc(endpoint, "replay", str(REPO_ROOT / "pyproject.toml"))
    assert foreign.returncode == 2 and "not an MCAP file" in foreign.stderr
    for bad in (no_step, dead, foreign):
        assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr


def test_replay_publishes_the_recorded_step_events_with_their_timing(endpoint, recorded):
    """A subscriber to the events topic receives the recorded step events, byte for byte,
    spaced as recorded (scaled by --speed)."""
    path, _ = recorded
    rec = read_recording(path)
    expected = rec.of_type("torc.StepEvent")
    got: list[tuple[float, m.StepEvent]] = []
    done = threading.Event()
    speed = 4.0

    def on_event(event: m.StepEvent) -> None:
        import time

        got.append((time.monotonic(), event))
        if len(got) == len(expected):
            done.set()

    with Bus.connect(endpoint, "replay-test") as bus:
        bus.subscribe(K.Keys(REPLAY_NS).events(), m.StepEvent, on_event)
        run = torc(endpoint, "replay", str(path), "--speed", str(speed), ns=REPLAY_NS,
                   timeout_s=300.0)  # fmt: skip
        assert run.returncode == 0, run.stderr
        assert done.wait(10.0), f"{len(got)} of {len(expected)} step events came"
    assert [codec.encode(e) for _, e in got] == [r.payload for r in expected]
    assert f"published {len(expected)} step events" in run.stdout
    if len(expected) >= 2:
        recorded_gap = (expected[-1].time_ns - expected[0].time_ns) / 1e9 / speed
        replayed_gap = got[-1][0] - got[0][0]
        assert abs(replayed_gap - recorded_gap) < 0.5 + 0.2 * recorded_gap


@pytest.fixture(scope="module")
def console(endpoint, tmp_path_factory):
    """A web console alone in cell CONSOLE_NS; yields its URL."""
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium at /usr/bin/chromium (apt-get install chromium)")
    pytest.importorskip("playwright.sync_api")
    port = free_port()
    manifest = Manifest(
        name="replay_console",
        services=(ServiceSpec("console", "services.console", ("--port", str(port))),),
    )
    sup = Supervisor(manifest, endpoint, CONSOLE_NS, tmp_path_factory.mktemp("console-logs"))
    sup.start()
    try:
        sup.wait_ready(60.0)
        yield f"http://127.0.0.1:{port}/"
    finally:
        sup.stop()


def test_a_replay_into_a_running_console_shows_its_steps(endpoint, recorded, console):
    """In a real browser, the console of the cell a recording is replayed into lists each
    recorded step in its history and shows the last step's image."""
    from playwright.sync_api import sync_playwright

    path, _ = recorded
    rec = read_recording(path)
    events = [codec.decode(r.payload, m.StepEvent) for r in rec.of_type("torc.StepEvent")]
    episode_id = rec.info["episode_id"]
    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(console)
        page.wait_for_function("document.getElementById('link').textContent === 'live'")
        run = torc(endpoint, "replay", str(path), "--speed", "8", ns=CONSOLE_NS,
                   timeout_s=300.0)  # fmt: skip
        assert run.returncode == 0, run.stderr
        rows = page.locator("#history tbody tr")
        last = f"{episode_id}/{events[-1].record.step}"
        page.wait_for_selector(f'#history tbody tr[data-step="{last}"]', timeout=10_000)
        shown = sorted(rows.evaluate_all("rs => rs.map(r => r.dataset.step)"))
        assert shown == sorted(f"{episode_id}/{e.record.step}" for e in events)
        assert page.locator("#image").get_attribute("data-step") == last
        assert (
            page.locator("#caption")
            .inner_text()
            .startswith(f"episode {episode_id}, step {events[-1].record.step}: policy ")
        )
        if events[-1].snapshot_png:
            page.wait_for_function("document.getElementById('image').naturalWidth > 0")
        page.screenshot(path=str(SHOTS / "replay.png"))
        browser.close()
