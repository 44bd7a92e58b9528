"""Console figures: delay from a step event on the bus to its picture on the page, and the
console process's CPU use while idle and during an episode.

Starts a cell (sim, perception, grasp, motion, RANDOM, planner with snapshots, console) on an
in-process router and opens the console in headless chromium (Playwright). Then:

1. idle: the page is open and nothing runs, for `--idle-s` seconds; the console's CPU time
   is read from /proc/<pid>/stat (utime + stime);
2. episode: one RANDOM episode on `--scene`; for each step, the delay from this process
   receiving the `StepEvent` (a subscriber on the same router as the console) to the page's
   ``onload`` of that step's picture (``window.torc.shown``, same clock); and the console's
   CPU over the episode;
3. synthetic: the episode's real snapshots published again `--n` times as new step events
   by this process; delay from just before `publish` to the picture on the page.

CPU is given in % of one core. Run: ``.venv/bin/python -m benchmarks.console_latency``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import threading
import time
from pathlib import Path

from protocol import keys as K
from protocol import messages as m
from protocol.bus import Bus
from protocol.router import Router
from services.launch.demo import free_port
from services.launch.manifest import Manifest, ServiceSpec, lean_cell
from services.launch.supervisor import Supervisor, sigterm_exits

NS = "latency"
CHROMIUM = "/usr/bin/chromium"
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU time of process `pid` so far [s] (/proc/<pid>/stat fields 14, 15)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def manifest(port: int) -> Manifest:
    return lean_cell(
        "console_latency", ServiceSpec("console", "services.console", ("--port", str(port)))
    )


def summary(delays_ms: list[float]) -> str:
    xs = sorted(delays_ms)
    p90 = xs[int(0.9 * (len(xs) - 1))]
    return f"median {statistics.median(xs):6.1f} ms   p90 {p90:6.1f} ms   max {xs[-1]:6.1f} ms"


def wait_shown(page, key: str, timeout_s: float = 30.0) -> float:
    """Date.now() [ms] at which the page showed step `key`'s picture."""
    page.wait_for_function(f"window.torc.shown['{key}'] !== undefined", timeout=timeout_s * 1e3)
    return float(page.evaluate(f"window.torc.shown['{key}']"))


def main() -> None:
    sigterm_exits()  # a SIGTERM still stops the services this script starts
    from playwright.sync_api import sync_playwright

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="demo", help="scene of the episode (default demo)")
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument("--idle-s", type=float, default=20.0, help="idle window [s] (default 20)")
    parser.add_argument("--n", type=int, default=30, help="synthetic step events (default 30)")
    args = parser.parse_args()

    port = free_port()
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    with Router(free_port()) as router, Supervisor(manifest(port), router.endpoint, NS) as sup:
        sup.wait_ready(180.0)
        pid = sup.pids()["console-0"]
        bus = Bus.connect(router.endpoint, "latency")
        keys = K.Keys(NS)
        received: dict[str, float] = {}
        events: list[m.StepEvent] = []
        got = threading.Condition()

        def on_event(event: m.StepEvent) -> None:
            with got:
                received[f"{event.episode_id}/{event.record.step}"] = time.time() * 1e3
                events.append(event)
                got.notify_all()

        bus.subscribe(keys.events(), m.StepEvent, on_event)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True)
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("#services tbody tr")
            time.sleep(2.0)  # let the page settle before the idle window

            c0, t0 = cpu_s(pid), time.monotonic()
            time.sleep(args.idle_s)
            idle = (cpu_s(pid) - c0) / (time.monotonic() - t0)

            request = m.EpisodeRequest(
                scene=args.scene, policy="random", seed=args.seed, max_picks=10,
                episode_id=f"latency-{int(time.time())}",
            )  # fmt: skip
            c0, t0 = cpu_s(pid), time.monotonic()
            result = bus.call(
                keys.endpoint(K.PLANNER, K.PLANNER_RUN), request, m.EpisodeResult, 900.0
            )
            keys_ep = [f"{request.episode_id}/{s.step}" for s in result.steps]
            shown = [wait_shown(page, k) for k in keys_ep]
            busy = (cpu_s(pid) - c0) / (time.monotonic() - t0)
            with got:
                got.wait_for(lambda: all(k in received for k in keys_ep), 5.0)
            episode_ms = [s - received[k] for k, s in zip(keys_ep, shown, strict=True)]

            synthetic_ms = []
            snapshots = [e for e in events if e.snapshot_png]
            for i in range(args.n):
                source = snapshots[i % len(snapshots)]
                record = dataclasses.replace(source.record, step=i)
                event = m.StepEvent(
                    episode_id="synthetic", record=record, snapshot_png=source.snapshot_png
                )
                sent = time.time() * 1e3
                bus.publish(keys.events(), event)
                synthetic_ms.append(wait_shown(page, f"synthetic/{i}") - sent)
                time.sleep(0.2)
            browser.close()
        bus.close()

    size_kb = statistics.median(len(e.snapshot_png) for e in snapshots) / 1e3
    print(f"episode: scene {args.scene}, {len(result.steps)} steps, {result.total_s:.1f} s, "
          f"{result.reason}; snapshot PNG median {size_kb:.0f} kB")  # fmt: skip
    print(f"step event -> picture on the page, episode ({len(episode_ms)} steps): "
          f"{summary(episode_ms)}")  # fmt: skip
    print(f"step event -> picture on the page, synthetic ({args.n} events):  "
          f"{summary(synthetic_ms)}")  # fmt: skip
    print(f"console CPU, page open and idle ({args.idle_s:g} s): {100 * idle:5.1f} % of a core")
    print(
        f"console CPU, during the episode ({result.total_s:.0f} s): {100 * busy:5.1f} % of a core"
    )
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
