"""MuJoCo simulation of the torc cell: scenes, the Panda, the camera, trajectory execution.

Entry point: `Simulator(load_scene(path), load_robot())`.
"""

from services.sim.camera import Frame
from services.sim.scene import Scene, load_scene, save_scene
from services.sim.simulator import OBSERVE_Q, ExecutionOutcome, Simulator, TrajectorySegment

__all__ = [
    "OBSERVE_Q",
    "ExecutionOutcome",
    "Frame",
    "Scene",
    "Simulator",
    "TrajectorySegment",
    "load_scene",
    "save_scene",
]
