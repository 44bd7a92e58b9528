"""Cost of one physics step of a scene's world, by MuJoCo stage, while the arm moves.

Settles the scene at the observe pose, then servos the arm along a smooth joint-space
sinusoid for `--steps` physics steps, as `Simulator.execute` does, and prints the wall time
per `mj_step` called from Python and MuJoCo's own per-stage timers (`mjData.timer`): how
much of a step is collision, the constraint solver, integration. The simulator's share of
an episode is mostly these steps (a pick's trajectories are a few thousand of them, at the
motion service's scaled velocity, acceleration and jerk limits): the count of `mj_step`
calls per pick is in `benchmarks.profile_episode`'s profile.

With `--recording DIR` (a ``benchmarks.profile_episode --record`` folder) it replays that
episode's simulator requests instead (the reset, then every execute, in order) and prints
the same timers over all of its physics steps: the stages as a real pick spends them, with
contacts while grasping and carrying.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.physics_step [--scenes demo clutter_0000]``
or ``... -m benchmarks.physics_step --recording out/rec_demo``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import mujoco
import numpy as np

from benchmarks.settled import settled_at_observe
from services.robot.model import load_robot
from services.sim.simulator import OBSERVE_Q

STAGES = (
    ("step", "mjTIMER_STEP"),
    ("  position", "mjTIMER_POSITION"),
    ("    kinematics", "mjTIMER_POS_KINEMATICS"),
    ("    collision", "mjTIMER_POS_COLLISION"),
    ("      broad phase", "mjTIMER_COL_BROAD"),
    ("      narrow phase", "mjTIMER_COL_NARROW"),
    ("    constraint making", "mjTIMER_POS_MAKE"),
    ("  velocity", "mjTIMER_VELOCITY"),
    ("  actuation", "mjTIMER_ACTUATION"),
    ("  constraint solver", "mjTIMER_CONSTRAINT"),
    ("  integration", "mjTIMER_ADVANCE"),
)


def _print_timers(data: mujoco.MjData) -> None:
    for label, timer_name in STAGES:
        timer = data.timer[int(getattr(mujoco.mjtTimer, timer_name))]
        if timer.number:
            print(f"  {label:<24}{timer.duration / timer.number * 1e6:7.1f} us")


def replay(recording: Path) -> None:
    """MuJoCo's stage timers over the physics steps of a recorded episode's executions."""
    from protocol import codec
    from services.sim.service import SimConfig, SimService

    requests = sorted(recording.glob("*-sim-*.req"))
    if not any(p.stem.endswith("-execute") for p in requests):
        raise SystemExit(f"no recorded sim executions in {recording}")
    service = SimService(SimConfig())
    routes = {ep.name: (ep.request, ep.handler) for ep in service.endpoints()}
    executions, t0, data = 0, 0.0, None
    for path in requests:
        endpoint = path.stem.rsplit("-", 1)[-1]
        if endpoint not in ("reset", "execute"):
            continue
        request_type, handler = routes[endpoint]
        request = codec.decode(path.read_bytes(), request_type)
        if endpoint == "reset":
            handler(request)
            data = service.sim.data  # timers from the episode's first execution on
            for timer in data.timer:
                timer.duration, timer.number = 0.0, 0
            continue
        start = time.perf_counter()
        handler(request)
        t0 += time.perf_counter() - start
        executions += 1
    if data is None:
        raise SystemExit(f"no recorded sim reset in {recording}")
    steps = data.timer[int(mujoco.mjtTimer.mjTIMER_STEP)].number
    print(
        f"{recording}: {executions} executions, {steps} physics steps, "
        f"{t0 / max(steps, 1) * 1e6:.1f} us per step of execution wall time (the servo loop, "
        f"its checks and the held-object queries included)"
    )
    _print_timers(data)
    service.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["demo", "clutter_0000"])
    parser.add_argument("--steps", type=int, default=3000, help="physics steps timed (3000)")
    parser.add_argument(
        "--recording", type=Path, help="replay this profile_episode --record folder instead"
    )
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    print(f"load at start: {os.getloadavg()[0]:.2f}")
    if args.recording is not None:
        replay(args.recording)
        print(f"load at end: {os.getloadavg()[0]:.2f}")
        return
    robot = load_robot()
    for name in args.scenes:
        sim = settled_at_observe(name, robot)
        model, data = sim.model, sim.data
        for timer in data.timer:
            timer.duration, timer.number = 0.0, 0
        q0 = np.asarray(OBSERVE_Q)
        rates = np.array([1.0, 0.7, 0.5, 0.9, 1.1, 0.6, 0.8])  # [rad/s], one per joint
        dt = model.opt.timestep
        ctrl = data.ctrl[:7]
        t0 = time.perf_counter()
        for i in range(args.steps):
            ctrl[:] = q0 + 0.3 * np.sin(i * dt * rates)
            mujoco.mj_step(model, data)
        wall_us = (time.perf_counter() - t0) / args.steps * 1e6
        print(
            f"{name}: {model.ngeom} geoms, {model.nv} dofs, timestep {dt * 1e3:g} ms; "
            f"{wall_us:.1f} us per step from Python (the loop's own work included); "
            f"{data.ncon} contacts at the end"
        )
        _print_timers(data)
        sim.close()
    print(f"load at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
