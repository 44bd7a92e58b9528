"""Tests of Pink straight-line hand moves (services/motion/cartesian.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from protocol.errors import PlanningFailed
from services.motion.cartesian import CartesianConfig, CartesianPlanner
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.kinematics import fk_hand, seeds_toward, solve_ik_multi
from services.robot.model import load_robot

HAND_DOWN = np.diag([1.0, -1.0, -1.0])  # hand z along world -z


@pytest.fixture(scope="module")
def setup():
    robot = load_robot()
    collision = RobotCollision(robot)
    planner = CartesianPlanner(robot, collision, CartesianConfig())
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = HAND_DOWN, [0.5, 0.0, 0.1334]  # top-down grasp, TCP at z = 0.03 m
    q_grasp = solve_ik_multi(robot, T, seeds_toward(robot, T[:3, 3]))
    return robot, planner, T, q_grasp


def _line_deviation_m(points: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    d = p1 - p0
    t = np.clip((points - p0) @ d / (d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (p0 + t[:, None] * d), axis=1)


def test_lift_keeps_hand_on_vertical_line(setup):
    """A 0.15 m world-z lift stays within 1 cm of the line, keeps orientation, ends on goal."""
    robot, planner, T, q_grasp = setup
    scene = CollisionScene(tree=None, table_margin_m=0.0)
    path = planner.offset(q_grasp, [0.0, 0.0, 0.15], scene, frame="world")
    hands = np.array([fk_hand(robot, q) for q in path.q_rad])
    goal = T[:3, 3] + [0.0, 0.0, 0.15]
    assert np.max(_line_deviation_m(hands[:, :3, 3], T[:3, 3], goal)) < 0.01
    assert np.linalg.norm(hands[-1, :3, 3] - goal) < 2e-3
    assert np.max(np.abs(hands[:, :3, :3] - HAND_DOWN)) < 0.02
    assert np.all(np.diff(hands[:, 2, 3]) > 0.0)  # monotone rise
    assert path.max_deviation_m < 0.01


def test_approach_along_hand_z(setup):
    """A 0.10 m move along hand z from the pre-grasp lands on the grasp pose."""
    robot, planner, T, q_grasp = setup
    T_pre = T.copy()
    T_pre[2, 3] += 0.10
    q_pre = solve_ik_multi(robot, T_pre, [q_grasp])
    path = planner.offset(q_pre, [0.0, 0.0, 0.10], CollisionScene(tree=None, table_margin_m=0.0),
                          frame="hand")  # fmt: skip
    assert np.linalg.norm(fk_hand(robot, path.q_rad[-1])[:3, 3] - T[:3, 3]) < 2e-3
    assert np.allclose(path.q_rad[0], q_pre)


def test_lift_into_obstacle_fails(setup):
    """A patch of points 8 cm over the wrist, clear at the start, makes the lift fail midway."""
    _robot, planner, _T, q_grasp = setup
    a, b, radius = planner.collision.capsules_world(q_grasp)
    wrist = planner.collision.link_mask({"panda_link6", "panda_link7", "panda_hand"})
    top_z = float(np.max(np.maximum(a[wrist, 2], b[wrist, 2]) + radius[wrist]))
    xs, ys = np.meshgrid(np.arange(0.45, 0.61, 0.01), np.arange(-0.12, 0.13, 0.01))
    patch = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, top_z + 0.08)], axis=1)
    scene = CollisionScene(tree=cKDTree(patch), table_margin_m=0.0)
    assert planner.collision.is_valid(q_grasp, scene)
    with pytest.raises(PlanningFailed) as info:
        planner.offset(q_grasp, [0.0, 0.0, 0.15], scene, frame="world")
    assert 0.3 < info.value.evidence["fraction_done"] < 0.7
    assert info.value.evidence["clearance_m"]["points_m"] < 0.01


def test_attached_object_blocks_lift(setup):
    """An obstacle that only the carried object would hit makes the lift fail."""
    _robot, planner, T, q_grasp = setup
    # a bar 16 cm long along hand x, held 10-13 cm below the hand frame (between the pads)
    bar = [[x, 0.0, z] for x in np.arange(-0.08, 0.081, 0.01) for z in (0.10, 0.13)]
    obstacle = cKDTree([[T[0, 3] + 0.08, T[1, 3], T[2, 3] - 0.05]])  # 5 cm above the bar end
    free = CollisionScene(tree=obstacle, table_margin_m=0.0, margin_m=0.005)
    assert planner.offset(q_grasp, [0.0, 0.0, 0.15], free, frame="world").q_rad.shape[1] == 7
    carried = replace(free, attached_hand_m=np.array(bar), attached_vs_table=False)
    with pytest.raises(PlanningFailed) as info:
        planner.offset(q_grasp, [0.0, 0.0, 0.15], carried, frame="world")
    assert info.value.evidence["clearance_m"]["attached_points_m"] < 0.005
