"""Cost of one physics step of a scene's world, by MuJoCo stage, while the arm moves.

Settles the scene at the observe pose, then servos the arm along a smooth joint-space
sinusoid for `--steps` physics steps, as `Simulator.execute` does, and prints the wall time
per `mj_step` called from Python and MuJoCo's own per-stage timers (`mjData.timer`): how
much of a step is collision, the constraint solver, integration. The simulator's share of
an episode is mostly these steps (a pick's trajectories are a few thousand of them, at the
motion service's scaled velocity, acceleration and jerk limits): the count of `mj_step`
calls per pick is in `benchmarks.profile_episode`'s profile.

Run: ``MUJOCO_GL=egl .venv/bin/python -m benchmarks.physics_step [--scenes demo clutter_0000]``.
"""

from __future__ import annotations

import argparse
import os
import time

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["demo", "clutter_0000"])
    parser.add_argument("--steps", type=int, default=3000, help="physics steps timed (3000)")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    robot = load_robot()
    print(f"load at start: {os.getloadavg()[0]:.2f}")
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
        for label, timer_name in STAGES:
            timer = data.timer[int(getattr(mujoco.mjtTimer, timer_name))]
            if timer.number:
                print(f"  {label:<24}{timer.duration / timer.number * 1e6:7.1f} us")
        sim.close()
    print(f"load at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
