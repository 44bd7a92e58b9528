"""The console in a real browser (Debian's chromium, headless) over a cell of real services:
live services, steps as they happen, a policy switch from the page, HUMAN clicks."""

from __future__ import annotations

import json
import shutil
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from protocol.router import Router
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import REPO_ROOT, Supervisor
from tests.conftest import free_port

playwright = pytest.importorskip("playwright.sync_api")
pytestmark = pytest.mark.slow

CHROMIUM = Path("/usr/bin/chromium")
NS = "consoletest"
SCENE = "clutter_0048"  # the target has no valid grasp at the start; the ORACLE needs 3 picks
SHOTS = REPO_ROOT / "out" / "console"
README_SHOT = REPO_ROOT / "docs" / "img" / "console.png"
SERVICES = (
    "sim", "perception", "grasp", "motion", "policy/random", "policy/oracle", "policy/human",
    "planner", "console",
)  # fmt: skip


def _manifest(port: int) -> Manifest:
    modules = {
        "policy/random": "services.planner.policies.random",
        "policy/oracle": "services.planner.policies.oracle",
        "policy/human": "services.planner.policies.human",
        "planner": "services.planner",
        "console": "services.console",
    }
    specs = [
        ServiceSpec(name, modules.get(name, f"services.{name}"))
        for name in SERVICES
        if name != "console"
    ]
    specs.append(ServiceSpec("console", "services.console", ("--port", str(port))))
    return Manifest(name="console_test", services=tuple(specs))


@pytest.fixture(scope="module")
def cell(tmp_path_factory) -> Iterator[str]:
    """A router, the cell's services and its console; yields the console's URL."""
    if not CHROMIUM.exists():
        pytest.skip("needs Debian's chromium at /usr/bin/chromium (apt-get install chromium)")
    port = free_port()
    router = Router(free_port())
    sup = Supervisor(_manifest(port), router.endpoint, NS, tmp_path_factory.mktemp("logs"))
    sup.start()
    try:
        sup.wait_ready(180.0)
        yield f"http://127.0.0.1:{port}/"
    finally:
        sup.stop()
        router.close()


@pytest.fixture(scope="module")
def page(cell: str) -> Iterator[Any]:
    """One headless chromium page on the console, shared by the tests in order."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True)
        pg = browser.new_page(viewport={"width": 1400, "height": 1000})
        pg.goto(cell)
        yield pg
        browser.close()


def _state(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(url + "api/state", timeout=10) as r:
        return json.load(r)


def _wait_result(url: str, episode_id: str, timeout_s: float = 300.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        result = _state(url)["result"]
        if result is not None and result.get("episode_id") == episode_id:
            return result
        time.sleep(0.5)
    raise AssertionError(f"episode {episode_id} did not end within {timeout_s} s")


def _start_episode(page: Any, policy: str, max_picks: int) -> str:
    page.select_option("#scene-select", SCENE)
    page.select_option("#episode-policy", policy)
    page.fill("#max-picks", str(max_picks))
    page.click("#start")
    page.wait_for_function("document.querySelector('#episode-msg').textContent.length > 0")
    text = page.text_content("#episode-msg") or ""
    assert text.startswith("episode ") and text.endswith(" running"), text
    return text.split()[1]


def _switch(page: Any, policy: str) -> None:
    page.select_option("#policy-select", policy)
    page.click("#policy-form button")
    page.wait_for_function(
        "p => document.querySelector('#policy-msg').textContent.startsWith('active policy ' + p)",
        arg=policy,
    )


def _inside(labels: np.ndarray, object_id: int) -> tuple[int, int]:
    """The pixel (x, y) deepest inside the object's mask."""
    dist = cv2.distanceTransform((labels == object_id).astype(np.uint8), cv2.DIST_L2, 3)
    y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return int(x), int(y)


def _click_object(page: Any, labels: np.ndarray, object_id: int, hover_only: bool = False):
    """Hover (and click) the object in the displayed prompt image."""
    x, y = _inside(labels, object_id)
    box = page.locator("#image").bounding_box()
    h, w = labels.shape
    at = {"x": (x + 0.5) * box["width"] / w, "y": (y + 0.5) * box["height"] / h}
    page.hover("#image", position=at)
    if not hover_only:
        page.click("#image", position=at)


def test_page_shows_the_live_services(page):
    """Within a few seconds of opening, the page lists every service of the cell with its
    uptime and the planner's active policy."""
    t0 = time.monotonic()
    page.wait_for_function(
        f"document.querySelectorAll('#services tbody tr').length >= {len(SERVICES)}",
        timeout=10_000,
    )
    shown = {r.get_attribute("data-service") for r in page.query_selector_all("#services tbody tr")}
    assert shown == set(SERVICES)
    assert page.text_content("#active-policy") == "random"
    assert time.monotonic() - t0 < 10.0
    page.screenshot(path=str(SHOTS / "services.png"))


def test_each_step_is_shown_and_a_switch_changes_the_next_steps_policy(page, cell):
    """During an episode the page shows each new step's picture and history row; switching
    to ORACLE in the page after step 0 makes the later non-target steps ORACLE's."""
    episode = _start_episode(page, "random", max_picks=6)
    page.wait_for_selector(f"#history tr[data-step='{episode}/0']", timeout=120_000)
    _switch(page, "oracle")
    result = _wait_result(cell, episode)
    steps = result["steps"]
    policies = [s["policy"] for s in steps]
    assert policies[0] == "random", policies
    later = [p for p in policies[2:] if p != "target"]
    assert later and set(later) == {"oracle"}, policies
    page.wait_for_function(
        f"document.querySelectorAll('#history tr[data-step^=\"{episode}/\"]').length "
        f">= {len(steps)}"
    )
    last = f"{episode}/{len(steps) - 1}"
    page.wait_for_function(f"window.torc.shown['{last}'] !== undefined")
    shown = page.evaluate("Object.keys(window.torc.shown)")
    assert {f"{episode}/{k}" for k in range(len(steps))} <= set(shown)
    page.screenshot(path=str(SHOTS / "episode.png"), full_page=True)


def test_human_click_picks_that_object_and_a_blocked_one_is_refused(page, cell):
    """In HUMAN mode the prompt appears in the page; a click on an object without a valid
    grasp is refused with its reason, a click on a candidate is the robot's next pick."""
    episode = _start_episode(page, "human", max_picks=1)  # one pick: the one clicked
    page.wait_for_function("window.torc.promptReady !== undefined", timeout=120_000)
    prompt = page.evaluate("window.torc.prompt")
    assert prompt["episode_id"] == episode and prompt["step"] == 0
    with urllib.request.urlopen(cell.rstrip("/") + prompt["labels"], timeout=10) as r:
        data = json.load(r)
    import base64

    raw = np.frombuffer(
        base64.b64decode(data["data"]), np.uint8 if data["bytes_per_px"] == 1 else "<u2"
    )
    labels = raw.reshape(data["height"], data["width"])
    candidates = [c["object_id"] for c in prompt["candidates"]]
    blocked = [int(i) for i, why in prompt["objects"].items() if why and (labels == int(i)).any()]
    assert blocked, f"scene {SCENE} should show an object without a valid grasp: {prompt}"

    _click_object(page, labels, blocked[0])
    page.wait_for_function("document.querySelector('#answer').textContent.startsWith('refused')")
    assert page.text_content("#answer") == "refused: " + prompt["objects"][str(blocked[0])]
    assert "no valid grasp" in (page.text_content("#answer") or "")

    chosen = max(candidates, key=lambda c: int((labels == c).sum()))
    _click_object(page, labels, chosen, hover_only=True)
    assert "click to remove it" in (page.text_content("#tip") or "")
    page.screenshot(path=str(SHOTS / "human_prompt.png"), full_page=True)
    _click_object(page, labels, chosen)
    page.wait_for_function("document.querySelector('#answer').textContent.endsWith('chosen')")
    result = _wait_result(cell, episode)
    step0 = result["steps"][0]
    assert (step0["policy"], step0["object_id"]) == ("human", chosen)
    assert step0["outcome"] == "picked", step0
    page.wait_for_selector(f"#history tr[data-step='{episode}/0']")
    page.screenshot(path=str(SHOTS / "human_done.png"), full_page=True)
    README_SHOT.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(SHOTS / "human_prompt.png", README_SHOT)
