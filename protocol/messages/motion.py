"""Motion planning and execution messages: joint trajectories and their outcome."""

from __future__ import annotations

from typing import Literal

import numpy as np

from protocol.codec import array, message, struct
from protocol.messages.grasp import Grasp
from protocol.messages.scene import BinSpec, SceneState

SegmentName = Literal["approach", "grasp", "extraction", "deposition", "retreat", "move"]
GripperCommand = Literal["none", "open", "close"]


@struct
class TrajectorySegment:
    """A time-stamped joint trajectory followed by a gripper command.

    The arm follows the C2 cubic spline through the samples, at rest at both ends (scipy
    `CubicSpline(times_s, q_rad, bc_type="clamped")`, `services.robot.trajectory`); an
    executor refuses one that breaks the arm's limits or does not start where the arm is.

    Attributes:
        name: which motion of the pick this is.
        times_s: N increasing time stamps from the segment start [s], the first 0.
        q_rad: Nx7 arm joint positions [rad] (samples of the spline).
        gripper_after: what the gripper does once the arm reached the last waypoint.
        planning_s: time spent planning this segment [s].
    """

    name: SegmentName
    times_s: np.ndarray = array("<f8", (None,))
    q_rad: np.ndarray = array("<f8", (None, 7))
    gripper_after: GripperCommand
    planning_s: float

    def __post_init__(self) -> None:
        if len(self.times_s) != len(self.q_rad) or len(self.times_s) < 1:
            raise ValueError(
                f"times_s has {len(self.times_s)} stamps, q_rad {len(self.q_rad)} rows"
            )
        if np.any(np.diff(self.times_s) <= 0):
            raise ValueError("times_s must be strictly increasing")


@message("torc.PickRequest")
class PickRequest:
    """Plan the four motions that pick `object_id` and drop it into the bin.

    Attributes:
        object_id: the object to pick.
        grasps: its validated grasps, best first; the next is tried when one fails.
        scene: current scene state (obstacle points of every object).
        start_q_rad: arm joint positions at the start [rad].
        table_z_m: table top height [m].
        bin: the deposit bin.
    """

    object_id: int
    grasps: list[Grasp]
    scene: SceneState
    start_q_rad: np.ndarray = array("<f8", (7,))
    table_z_m: float
    bin: BinSpec


@message("torc.PickPlan")
class PickPlan:
    """A collision-checked pick: approach, grasp, extraction, deposition, then the retreat
    of the open hand out of the bin.

    Attributes:
        object_id: the object picked.
        grasp_index: index in the request's grasps of the grasp that worked.
        segments: the segments, in execution order.
        failures: one line per grasp tried before, saying which motion failed.
        elapsed_s: total planning time [s].
    """

    object_id: int
    grasp_index: int
    segments: list[TrajectorySegment]
    failures: list[str]
    elapsed_s: float


@message("torc.MoveRequest")
class MoveRequest:
    """Plan a collision-free joint motion to `goal_q_rad` (e.g. the observe pose).

    Attributes:
        start_q_rad: start joint positions [rad].
        goal_q_rad: goal joint positions [rad].
        scene: obstacle points.
        table_z_m: table top height [m].
        bin: the deposit bin (an obstacle).
    """

    start_q_rad: np.ndarray = array("<f8", (7,))
    goal_q_rad: np.ndarray = array("<f8", (7,))
    scene: SceneState
    table_z_m: float
    bin: BinSpec


@message("torc.MovePlan")
class MovePlan:
    """A single collision-free joint trajectory."""

    segment: TrajectorySegment


@message("torc.ExecuteRequest")
class ExecuteRequest:
    """Run joint trajectories on the physics (or robot), in order.

    Attributes:
        segments: trajectories to run, each followed by its gripper command.
        expected_object_id: the object the pick is meant to hold (0 for plain moves).
    """

    segments: list[TrajectorySegment]
    expected_object_id: int


@message("torc.ExecutionResult")
class ExecutionResult:
    """What the physics (or robot) did.

    Attributes:
        held_object_id: object held between the fingers when the gripper closed (0 = none).
        in_bin_ids: objects resting in the bin at the end.
        dropped_ids: objects that ended off the table and outside the bin (from physics).
        final_q_rad: arm joint positions at the end [rad].
        max_tracking_error_rad: largest joint tracking error during the run [rad].
        elapsed_s: wall time of the execution [s].
        sim_time_s: simulated time it took [s].
        reason: empty when all went as commanded, else what went wrong.
        disturbed_ids: objects the run moved more than the disturbance threshold (position
            or orientation) without picking them: neither the expected object nor the one
            the gripper closed on, not in the bin before and not dropped (drops are
            counted on their own).
    """

    held_object_id: int
    in_bin_ids: list[int]
    dropped_ids: list[int]
    final_q_rad: np.ndarray = array("<f8", (7,))
    max_tracking_error_rad: float
    elapsed_s: float
    sim_time_s: float
    reason: str
    disturbed_ids: list[int]
