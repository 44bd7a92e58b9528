"""Tests of OMPL joint-space planning (services/motion/global_planner.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from protocol.errors import InvalidRequest, PlanningFailed
from services.motion.global_planner import GlobalPlanner, GlobalPlannerConfig, query_seed
from services.motion.timing import densify
from services.robot.collision import CollisionScene, RobotCollision
from services.robot.model import load_robot

MARGIN_M = 0.02


@pytest.fixture(scope="module")
def setup():
    robot = load_robot()
    collision = RobotCollision(robot)
    # The shortcut's time budget is only a safety net; a generous one keeps the pass count
    # the bound, so a loaded CI machine still gets the same path from the same query.
    planner = GlobalPlanner(
        robot, collision, GlobalPlannerConfig(time_limit_s=5.0, simplify_time_s=30.0)
    )
    home = np.array(robot.spec.home_q)
    start, goal = home.copy(), home.copy()
    start[0], goal[0] = 1.3, -1.3  # hand swings from +y to -y through the x-z plane
    xs, zs = np.meshgrid(np.arange(0.2, 0.7, 0.01), np.arange(0.2, 0.75, 0.01))
    wall = np.stack([xs.ravel(), np.zeros(xs.size), zs.ravel()], axis=1)  # in y = 0
    tree = cKDTree(wall)
    scene = CollisionScene(tree=tree, margin_m=MARGIN_M)
    return robot, collision, planner, start, goal, tree, scene


def test_wall_forces_detour_with_clearance(setup):
    """A path around a wall of points keeps every interpolated state beyond the margin."""
    _, collision, planner, start, goal, tree, scene = setup
    straight = densify(np.stack([start, goal]), 0.01)
    assert min(collision.clearance_to_points(q, tree) for q in straight) < 0.0
    path = planner.plan(start, goal, scene)
    assert np.allclose(path.q_rad[0], start) and np.allclose(path.q_rad[-1], goal)
    assert np.max(np.abs(np.diff(path.q_rad, axis=0))) <= 0.05 + 1e-9
    dense = densify(path.q_rad, 0.005)
    clearance = np.array([collision.clearance_to_points(q, tree) for q in dense])
    assert clearance.min() > MARGIN_M - 0.005  # OMPL checks every 0.01 rad; 5 mm slack
    assert all(collision.is_valid(q, scene) for q in path.q_rad)


def test_goal_in_collision_raises_with_evidence(setup):
    """A goal inside the wall raises PlanningFailed naming the goal and its clearance."""
    _, _, planner, start, _, _, scene = setup
    blocked = start.copy()
    blocked[0] = 0.0  # hand in the wall plane
    with pytest.raises(PlanningFailed) as info:
        planner.plan(start, blocked, scene)
    evidence = info.value.evidence
    assert evidence["start_valid"] is True and evidence["goal_valid"] is False
    assert evidence["goal_clearance_m"]["points_m"] < MARGIN_M
    assert evidence["time_s"] == 0.0


def test_out_of_limits_start_is_invalid_request(setup):
    """A start beyond a joint limit is rejected before planning, naming the joint."""
    _, _, planner, start, goal, _, scene = setup
    bad = start.copy()
    bad[3] = 0.5  # joint 4 upper limit is -0.0698 rad
    with pytest.raises(InvalidRequest) as info:
        planner.plan(bad, goal, scene)
    assert info.value.evidence["joints"] == [3]


def test_same_query_same_path_and_seed_changes_it(setup):
    """A query is reproducible from its inputs; another configured seed gives another path."""
    robot, collision, planner, start, goal, _, scene = setup
    a, b = planner.plan(start, goal, scene), planner.plan(start, goal, scene)
    assert np.array_equal(a.q_rad, b.q_rad) and a.state_checks == b.state_checks
    other = GlobalPlanner(
        robot, collision, GlobalPlannerConfig(time_limit_s=5.0, simplify_time_s=30.0, seed=2)
    )
    assert not np.array_equal(other.plan(start, goal, scene).q_rad, a.q_rad)


def test_query_seed_depends_on_every_input(setup):
    """Start, goal, obstacles and margins each change the OMPL seed; it is never 0."""
    _, _, _, start, goal, tree, scene = setup
    base = query_seed(start, goal, scene, 1)
    moved = start.copy()
    moved[3] += 1e-6
    variants = [
        query_seed(moved, goal, scene, 1),
        query_seed(start, moved, scene, 1),
        query_seed(start, goal, CollisionScene(tree=cKDTree(tree.data[1:]), margin_m=MARGIN_M), 1),
        query_seed(start, goal, CollisionScene(tree=tree, margin_m=0.03), 1),
        query_seed(start, goal, scene, 2),
    ]
    assert base == query_seed(start, goal, scene, 1) and base > 0
    assert len({base, *variants}) == 6


def test_free_straight_segment_is_taken_without_sampling(setup):
    """With nothing in the way the path is the straight joint-space segment, checked densely."""
    _, _, planner, start, goal, _, _ = setup
    path = planner.plan(start, goal, CollisionScene(tree=None, margin_m=MARGIN_M))
    direction = (goal - start) / np.linalg.norm(goal - start)
    offsets = path.q_rad - start
    assert np.allclose(offsets - np.outer(offsets @ direction, direction), 0.0, atol=1e-9)
    assert path.plan_time_s == 0.0
    assert path.state_checks >= np.max(np.abs(goal - start)) / 0.01 - 2
