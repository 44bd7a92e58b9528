"""Grasp planning: antipodal, top-down footprint and side candidates, validation against the
scene, blocked-by relations."""

from services.grasp.candidates import Candidate, CandidateConfig, generate_candidates
from services.grasp.footprint import FootprintConfig, footprint_candidates
from services.grasp.hand import HandModel
from services.grasp.planner import GraspPlanner, GraspPlannerConfig, ObjectGrasps
from services.grasp.relations import blocked_by_weights
from services.grasp.side import SideConfig, side_candidates
from services.grasp.validate import GraspResult, GraspValidator, ValidationConfig

__all__ = [
    "Candidate",
    "CandidateConfig",
    "FootprintConfig",
    "GraspPlanner",
    "GraspPlannerConfig",
    "GraspResult",
    "GraspValidator",
    "HandModel",
    "ObjectGrasps",
    "SideConfig",
    "ValidationConfig",
    "blocked_by_weights",
    "footprint_candidates",
    "generate_candidates",
    "side_candidates",
]
