"""One benchmark over cells on two hosts: `torc cell` in two network namespaces, `torc bench
--connect` to their router.

The robot PC's namespace runs a bare `torc router` and one `torc cell`; the other host's
namespace runs one `torc cell` connected over the veth link. Once both announced themselves,
`torc bench --connect --cells 0` must find both, run episodes on both, record every episode
once and name each episode's cell, and the report must say where they ran. Then, in a
second run, the link to the second host goes down while both cells hold an episode: the
run must end with every episode recorded once, the lost one run again on the first host.
Needs root
and ``ip netns`` (skipped with the reason otherwise).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from services.bench.machine import cpu_description
from services.bench.records import load_records
from services.bench.runner import find_scenes
from tests.security.netns import Link, netns_reason, start_in, stop, wait_for

pytestmark = pytest.mark.slow
LINK = Link.of("s", 215)
PORT = 7447
CELL_UP_S = 300.0  # one cell's services up beside the other's, on a loaded 2-core machine [s]
BENCH_S = 600.0  # 2 (then 3) one-pick episodes over two cells [s]
LINK_CUT_AFTER_S = 1.0  # after the second host's cell joined the second run: it holds a job [s]
LEAN = """name = "lean"
[[service]]
name = "sim"
module = "services.sim"
[[service]]
name = "perception"
module = "services.perception"
[[service]]
name = "grasp"
module = "services.grasp"
[[service]]
name = "motion"
module = "services.motion"
[[service]]
name = "policy/random"
module = "services.planner.policies.random"
[[service]]
name = "planner"
module = "services.planner"
"""


def test_cells_of_two_hosts_share_one_benchmark(tmp_path: Path):
    reason = netns_reason()
    if reason:
        pytest.skip(reason)
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    (scene,) = find_scenes(None, 1)
    shutil.copy(scene, scenes / scene.name)
    manifest = tmp_path / "lean.toml"
    manifest.write_text(LEAN)
    router = f"tcp/{LINK.robot_ip}:{PORT}"
    cell_args = ["--connect", router, "--scenes", str(scenes), "--manifest", str(manifest)]
    procs: list[subprocess.Popen] = []
    LINK.make()
    try:
        log = {n: tmp_path / f"{n}.log" for n in ("router", "a", "b", "odd", "bench")}
        procs.append(start_in(LINK.robot, ["services.launch.cli", "router", "--listen",
                                           f"tcp/0.0.0.0:{PORT}"], log["router"]))  # fmt: skip
        wait_for(procs[-1], log["router"], "listening", 60.0)
        for name, netns in (("a", LINK.robot), ("b", LINK.gpu)):
            argv = ["services.launch.cli", "cell", *cell_args, "--prefix", f"host{name}",
                    "--log-dir", str(tmp_path / f"logs-{name}")]  # fmt: skip
            procs.append(start_in(netns, argv, log[name]))
        for name, proc in zip("ab", procs[1:], strict=True):
            wait_for(proc, log[name], "announced", CELL_UP_S)
        out = tmp_path / "run"
        argv = ["services.launch.cli", "bench", "--connect", router, "--cells", "0",
                "--policies", "random", "--trials", "2", "--max-picks", "1", "--scenes",
                str(scenes), "--out", str(out), "--manifest", str(manifest)]  # fmt: skip
        procs.append(start_in(LINK.robot, argv, log["bench"]))
        bench = procs[-1]
        try:
            bench.wait(timeout=BENCH_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the bench did not end:\n{log['bench'].read_text()[-3000:]}")
        text = log["bench"].read_text()
        assert bench.returncode == 0, text[-3000:]
        assert "cell hosta-0 on" in text and "cell hostb-0 on" in text, text[-3000:]
        records = load_records(out / "episodes.jsonl")
        assert sorted(r.trial for r in records) == [0, 1]
        assert {r.cell for r in records} == {"hosta-0", "hostb-0"}, [r.cell for r in records]
        # Each host's cell announced its CPU (both "hosts" are this machine).
        assert {r.versions["cpu"] for r in records} == {cpu_description()}
        assert "and 2 on " in (out / "report.html").read_text()
        # The second host goes away mid-episode: its job is run again on the first host.
        lost = tmp_path / "lost"
        argv[argv.index(str(out))] = str(lost)
        argv[argv.index("--trials") + 1] = "3"
        log["lost"] = tmp_path / "lost.log"
        procs.append(start_in(LINK.robot, argv, log["lost"]))
        wait_for(procs[-1], log["lost"], "cell hostb-0 on", 120.0)
        time.sleep(LINK_CUT_AFTER_S)  # both cells hold a job by now
        LINK.set_robot_end(False)
        try:
            procs[-1].wait(timeout=BENCH_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the bench did not end:\n{log['lost'].read_text()[-3000:]}")
        text = log["lost"].read_text()
        assert procs[-1].returncode == 0, text[-3000:]
        assert re.search(r"service error, running it again: .*torc/hostb-0/planner", text), text
        records = load_records(lost / "episodes.jsonl")
        assert sorted(r.trial for r in records) == [0, 1, 2]
        assert "hosta-0" in {r.cell for r in records}, [r.cell for r in records]
    finally:
        stop(procs)
        LINK.delete()
