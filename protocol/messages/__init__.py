"""Every torc wire message. Import messages from here."""

from protocol.messages.common import ErrorReply, HealthReply, HealthRequest
from protocol.messages.grasp import Grasp, GraspPlan, GraspRequest, ObjectGrasps
from protocol.messages.motion import (
    ExecuteRequest,
    ExecutionResult,
    MovePlan,
    MoveRequest,
    PickPlan,
    PickRequest,
    TrajectorySegment,
)
from protocol.messages.planner import (
    BlockedBy,
    Candidate,
    EpisodeRequest,
    EpisodeResult,
    SelectReply,
    SelectRequest,
    SetPolicyReply,
    SetPolicyRequest,
    StepEvent,
    StepRecord,
)
from protocol.messages.scene import (
    BinSpec,
    EpisodeInfo,
    EpisodeInfoRequest,
    ObjectSegment,
    PerceiveRequest,
    ResetRequest,
    SceneState,
)
from protocol.messages.sensing import CameraInfo, Observation, ObserveRequest

__all__ = [
    "BinSpec",
    "BlockedBy",
    "CameraInfo",
    "Candidate",
    "EpisodeInfo",
    "EpisodeInfoRequest",
    "EpisodeRequest",
    "EpisodeResult",
    "ErrorReply",
    "ExecuteRequest",
    "ExecutionResult",
    "Grasp",
    "GraspPlan",
    "GraspRequest",
    "HealthReply",
    "HealthRequest",
    "MovePlan",
    "MoveRequest",
    "ObjectGrasps",
    "ObjectSegment",
    "Observation",
    "ObserveRequest",
    "PerceiveRequest",
    "PickPlan",
    "PickRequest",
    "ResetRequest",
    "SceneState",
    "SelectReply",
    "SelectRequest",
    "SetPolicyReply",
    "SetPolicyRequest",
    "StepEvent",
    "StepRecord",
    "TrajectorySegment",
]
