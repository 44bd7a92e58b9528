"""Shared robot knowledge: the one place that sim, grasp and motion read the Panda from."""

from services.robot.model import PANDA, RobotModel, load_robot

__all__ = ["PANDA", "RobotModel", "load_robot"]
