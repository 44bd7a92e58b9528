"""Motion planning: OMPL joint-space moves, Pink Cartesian moves, timing, pick plans."""

from services.motion.cartesian import CartesianConfig, CartesianPath, CartesianPlanner
from services.motion.global_planner import GlobalPlanner, GlobalPlannerConfig, JointPath
from services.motion.pick import PickConfig, PickPlan, PickPlanner, Segment
from services.motion.scene import BinBox, PickScene
from services.motion.timing import TimedPath, TimingConfig, time_parameterize

__all__ = [
    "BinBox",
    "CartesianConfig",
    "CartesianPath",
    "CartesianPlanner",
    "GlobalPlanner",
    "GlobalPlannerConfig",
    "JointPath",
    "PickConfig",
    "PickPlan",
    "PickPlanner",
    "PickScene",
    "Segment",
    "TimedPath",
    "TimingConfig",
    "time_parameterize",
]
