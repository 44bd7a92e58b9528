"""A dataset scene's simulator settled at the observe pose, where the frame and physics
benchmarks start."""

from __future__ import annotations

from pathlib import Path

from services.robot.model import RobotModel
from services.sim.scene import load_scene
from services.sim.simulator import OBSERVE_Q, Simulator

SCENES = Path(__file__).resolve().parents[1] / "data" / "scenes"


def settled_at_observe(name: str, robot: RobotModel, settle_s: float = 0.5) -> Simulator:
    """The simulator of `data/scenes/<name>.json`, the arm at `OBSERVE_Q`, after `settle_s`
    of physics [s]."""
    sim = Simulator(load_scene(SCENES / f"{name}.json"), robot)
    sim.reset(OBSERVE_Q)
    sim.settle(settle_s)
    return sim
