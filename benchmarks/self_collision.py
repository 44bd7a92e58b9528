"""Where the simulator's mesh self-collision and the planners' capsule model disagree.

Samples random arm configurations and finger widths, asks the planners' model
(`RobotCollision.self_clearance`) whether the arm is clear of itself, and counts the
simulator's robot-robot contacts at each (kinematics only, no physics step).

    MUJOCO_GL=egl .venv/bin/python -m benchmarks.self_collision [--samples 3000]
"""

from __future__ import annotations

import argparse
from collections import Counter

import mujoco
import numpy as np

from services.robot import load_robot
from services.robot.collision import RobotCollision
from services.sim.scene import load_scene
from services.sim.service import SCENE_DIR
from services.sim.simulator import Simulator


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=3000, help="configurations (3000)")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed (0)")
    args = parser.parse_args(argv)
    robot = load_robot()
    sim = Simulator(load_scene(SCENE_DIR / "demo.json"), robot, sleep=False)
    planner = RobotCollision(robot)
    m, d = sim.model, sim.data
    rng = np.random.default_rng(args.seed)
    robot_geom = sim._geom_robot
    agree = Counter[str]()
    pairs: dict[bool, Counter[tuple[str, str]]] = {True: Counter(), False: Counter()}
    for _ in range(args.samples):
        q, width = rng.uniform(robot.lower_rad, robot.upper_rad), rng.uniform(0.0, 0.04)
        sim.place_objects({})
        d.qpos[sim._arm_qpos], d.qpos[sim._finger_qpos] = q, 0.5 * width
        mujoco.mj_forward(m, d)
        planner_clear = planner.self_clearance(q, 0.5 * width) > 0.0
        touching = set()
        for c in d.contact[: d.ncon]:
            if robot_geom[c.geom1] and robot_geom[c.geom2]:
                b1, b2 = m.body(m.geom_bodyid[c.geom1]).name, m.body(m.geom_bodyid[c.geom2]).name
                touching.add(tuple(sorted((b1, b2))))
        for pair in touching:
            pairs[planner_clear][pair] += 1
        agree[f"planner {'clear' if planner_clear else 'colliding'}, "
              f"sim {'touching' if touching else 'clear'}"] += 1  # fmt: skip
    print(f"{args.samples} random configurations (seed {args.seed})")
    for key, n in sorted(agree.items()):
        print(f"  {key}: {n} ({n / args.samples:.1%})")
    for clear in (True, False):
        label = "clear" if clear else "colliding"
        print(f"sim contacts where the planner says {label}:")
        for (a, b), n in pairs[clear].most_common():
            print(f"  {a} - {b}: {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
