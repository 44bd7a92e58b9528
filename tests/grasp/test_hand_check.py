"""The hand-only checks run on many poses at once, as the planner runs them."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pinocchio as pin

from services.grasp.candidates import Candidate
from services.grasp.validate import GraspValidator, ValidationConfig

TARGET = ((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))  # 5 x 5 x 10 cm box (1), extents and centre [m]
NEIGHBOUR = ((0.05, 0.05, 0.10), (0.5, 0.09, 0.05))  # a box (2) 4 cm beside it along y [m]
REGION = ((0.46, -0.10, 0.0), (0.54, -0.04, 0.12), [2])  # voxels hidden by 2, beside 1 [m]


def _top_down(x: float, y: float, z: float, yaw: float) -> Candidate:
    """A top-down grasp whose pads centre at (x, y, z) [m], closing axis at `yaw` [rad]."""
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(0.0, 0.0, yaw) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = np.array([x, y, z]) - 0.1037 * T[:3, 2]
    return Candidate(T, 0.05, 1.0, np.zeros((2, 3)))


def test_batched_statuses_equal_one_pose_at_a_time(
    robot, make_box_cloud, make_region_volume
) -> None:
    """`geometry_statuses` over poses of every outcome gives each pose's own `geometry_status`."""
    points = {1: make_box_cloud(*TARGET, seed=1)[0], 2: make_box_cloud(*NEIGHBOUR, seed=2)[0]}
    validator = GraspValidator(robot, ValidationConfig(), points, 0.0, make_region_volume([REGION]))
    candidates = [
        _top_down(x, y, z, yaw)
        for x in (0.48, 0.5, 0.52)
        for y in (-0.03, 0.0, 0.03, 0.2)
        for z in (0.002, 0.08)
        for yaw in (0.0, np.pi / 2, np.pi / 4)
    ]
    batched = list(validator.geometry_statuses(1, candidates))
    alone = [validator.geometry_status(1, c.T_world_hand) for c in candidates]
    assert batched == alone
    kinds = Counter(status for status, _ in batched)
    assert set(kinds) == {"table_collision", "self_collision", "empty", "blocked", "valid"}
    assert validator.geometry_statuses(1, []) == []
