"""`torc policy` and `torc episode` as a user runs them, against a cell that is already up."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from protocol.router import Router
from services.launch.manifest import Manifest, ServiceSpec
from services.launch.supervisor import REPO_ROOT, Supervisor
from tests.conftest import free_port

pytestmark = pytest.mark.slow
NS = "clitest"

# Two policies, and a planner that starts with the one the test switches away from.
MANIFEST = Manifest(
    name="cli_live",
    services=(
        ServiceSpec("sim", "services.sim"),
        ServiceSpec("perception", "services.perception"),
        ServiceSpec("grasp", "services.grasp"),
        ServiceSpec("motion", "services.motion"),
        ServiceSpec("policy/random", "services.planner.policies.random"),
        ServiceSpec("policy/oracle", "services.planner.policies.oracle"),
        ServiceSpec("planner", "services.planner", args=("--policy", "oracle", "--no-snapshots")),
    ),
)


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


def torc(endpoint: str, *argv: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    """Run ``torc ARGV --connect ENDPOINT --ns NS`` in its own process."""
    return subprocess.run(
        [sys.executable, "-m", "services.launch.cli", *argv, "--connect", endpoint, "--ns", NS],
        capture_output=True, text=True, timeout=timeout_s, cwd=REPO_ROOT,
        env=dict(os.environ, MUJOCO_GL="egl"),
    )  # fmt: skip


def test_switch_policy_refuse_an_unknown_one_then_run_an_episode(endpoint):
    """list shows both policies with oracle active; `use random` switches; `use nonexistent`
    exits 2 and leaves random active; `episode` prints one line per pick and its summary."""
    listed = torc(endpoint, "policy", "list")
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout.splitlines()[1:] == [
        "* oracle            1",
        "  random            1",
        "active: oracle",
    ]

    used = torc(endpoint, "policy", "use", "random")
    assert used.returncode == 0, used.stderr
    assert "active policy random (was oracle)" in used.stdout

    refused = torc(endpoint, "policy", "use", "nonexistent")
    assert refused.returncode == 2
    assert "policy 'nonexistent' has no live service" in refused.stderr
    assert "running: oracle, random" in refused.stderr
    assert torc(endpoint, "policy", "list").stdout.splitlines()[-1] == "active: random"
    status = torc(endpoint, "status")
    assert re.search(r"planner .*, active policy random$", status.stdout, re.MULTILINE)

    not_live = torc(endpoint, "episode", "--scene", "demo", "--policy", "dg_select")
    assert not_live.returncode == 2 and "has no live service" in not_live.stderr

    run = torc(
        endpoint, "episode", "--scene", "demo", "--policy", "random", "--max-picks", "3",
        timeout_s=600.0,
    )  # fmt: skip
    steps = [line for line in run.stdout.splitlines() if line.startswith("step ")]
    summary = [line for line in run.stdout.splitlines() if line.startswith("[episode] ")][-1]
    picks = int(re.search(r"; picks (\d+),", summary).group(1))  # type: ignore[union-attr]
    assert run.returncode == (0 if "SUCCESS: target_picked" in summary else 1), run.stderr
    assert "FAILURE: pick_budget_spent" in summary or run.returncode == 0, summary
    assert [int(s.split()[1].rstrip(":")) for s in steps] == list(range(len(steps)))
    assert len(steps) == picks and 1 <= picks <= 3
    assert all(s.split()[2] in ("random", "target") for s in steps)
    assert "hidden" in steps[0]  # the demo's target starts hidden: RANDOM chose first
