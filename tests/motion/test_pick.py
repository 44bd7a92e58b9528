"""Tests of full pick plans (services/motion/pick.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from protocol.errors import NotFound, PlanningFailed
from services.motion.pick import PickConfig, PickPlanner
from services.robot.collision import CollisionScene
from services.robot.kinematics import fk_hand, seeds_toward, solve_ik_multi
from services.robot.model import load_robot

BIN = ([0.35, -0.62, 0.0], [0.30, 0.26], 0.10)  # inner floor centre, inner size, wall [m]
HAND_DOWN = np.diag([1.0, -1.0, -1.0])


def _box_surface(centre, size, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` points on the top and four sides of an axis-aligned box [m] (camera-like cloud)."""
    size = np.asarray(size, float)
    points = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 5, n)
    for f, (axis, sign) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1), (2, 1)]):
        points[face == f, axis] = sign * size[axis] / 2
    return points + np.asarray(centre, float)


def cluttered_scene(n_per_object: int = 2000, seed: int = 0) -> dict[int, np.ndarray]:
    """Six boxes on the table; object 0 is a 5 x 5 x 6 cm box centred at (0.5, 0, 0.03)."""
    rng = np.random.default_rng(seed)
    boxes = [
        ((0.50, 0.00, 0.03), (0.05, 0.05, 0.06)),
        ((0.50, 0.18, 0.04), (0.06, 0.08, 0.08)),
        ((0.65, -0.15, 0.05), (0.08, 0.06, 0.10)),
        ((0.70, 0.12, 0.03), (0.07, 0.07, 0.06)),
        ((0.38, -0.20, 0.04), (0.05, 0.09, 0.08)),
        ((0.80, -0.05, 0.06), (0.06, 0.06, 0.12)),
    ]
    return {i: _box_surface(c, s, n_per_object, rng) for i, (c, s) in enumerate(boxes)}


def top_down_grasp(robot, tcp_xyz, pregrasp_m: float = 0.10):
    """(T_world_hand, q_grasp, q_pregrasp, width_m) with the TCP at `tcp_xyz` [m]."""
    T = np.eye(4)
    T[:3, :3] = HAND_DOWN
    T[:3, 3] = np.asarray(tcp_xyz) + np.array([0.0, 0.0, robot.spec.hand.tcp_offset_m])
    q = solve_ik_multi(robot, T, seeds_toward(robot, T[:3, 3]))
    T_pre = T.copy()
    T_pre[2, 3] += pregrasp_m
    q_pre = solve_ik_multi(robot, T_pre, [q])
    return T, q, q_pre, 0.08


@pytest.fixture(scope="module")
def setup():
    robot = load_robot()
    planner = PickPlanner(robot, PickConfig())
    return robot, planner, np.array(robot.spec.home_q), cluttered_scene()


def test_full_pick_is_continuous_and_ends_over_bin(setup):
    """Five segments, continuous joints, gripper commands in order, release low in the bin."""
    robot, planner, home, points = setup
    grasp = top_down_grasp(robot, [0.5, 0.0, 0.03])
    plan = planner.plan(home, [grasp], 0, points, 0.0, BIN)
    names = [s.name for s in plan.segments]
    assert names == ["approach", "grasp", "extraction", "deposition", "retreat"]
    assert [s.gripper_after for s in plan.segments] == ["open", "close", "none", "open", "none"]
    assert np.allclose(plan.segments[0].q_rad[0], home)
    assert np.allclose(plan.segments[0].q_rad[-1], grasp[2])
    for before, after in zip(plan.segments[:-1], plan.segments[1:], strict=True):
        assert np.allclose(before.q_rad[-1], after.q_rad[0], atol=1e-9)
    for segment in plan.segments:
        assert segment.times_s.shape == (len(segment.q_rad),) and segment.times_s[0] == 0.0
        assert np.max(np.abs(np.diff(segment.q_rad, axis=0))) <= 0.05 + 1e-9
        assert segment.planning_time_s > 0.0
    T_grasp_end = fk_hand(robot, plan.segments[1].q_rad[-1])
    assert np.linalg.norm(T_grasp_end[:3, 3] - grasp[0][:3, 3]) < 2e-3
    T_lift_end = fk_hand(robot, plan.segments[2].q_rad[-1])
    assert T_lift_end[2, 3] - T_grasp_end[2, 3] == pytest.approx(0.15, abs=2e-3)
    T_place = fk_hand(robot, plan.segments[3].q_rad[-1])
    assert np.all(np.abs(T_place[:2, 3] - np.array(BIN[0][:2])) < np.array(BIN[1]) / 2)
    assert T_place[2, 2] < -0.99  # pointing down
    hang_m = T_lift_end[2, 3] - 0.15 - 0.0  # the grasped box's bottom is on the table (z = 0)
    bottom_z = T_place[2, 3] - hang_m
    cfg = planner.config
    assert bottom_z == pytest.approx(BIN[0][2] + cfg.release_height_m, abs=0.02)
    T_retreat = fk_hand(robot, plan.segments[4].q_rad[-1])
    assert np.allclose(T_retreat[:2, 3], T_place[:2, 3], atol=2e-3)
    assert T_retreat[2, 3] > T_place[2, 3] + 0.05  # the open hand leaves the bin upwards
    assert plan.grasp_index == 0 and plan.failed_grasps == ()


def test_approach_clears_every_point(setup):
    """Every approach waypoint keeps the configured margin from all points, target included."""
    robot, planner, home, points = setup
    plan = planner.plan(home, [top_down_grasp(robot, [0.5, 0.0, 0.03])], 0, points, 0.0, BIN)
    scene = CollisionScene(tree=cKDTree(np.concatenate(list(points.values()))),
                           margin_m=planner.config.margin_m)  # fmt: skip
    assert all(planner.collision.is_valid(q, scene) for q in plan.segments[0].q_rad)


def test_failing_grasp_is_skipped_and_reported(setup):
    """A grasp inside a neighbour is rejected with its reason, and the next grasp is used."""
    robot, planner, home, points = setup
    blocked = top_down_grasp(robot, [0.50, 0.18, 0.04])  # pre-grasp inside object 1's cloud
    blocked = (blocked[0], blocked[1], blocked[1], blocked[3])
    good = top_down_grasp(robot, [0.5, 0.0, 0.03])
    plan = planner.plan(home, [blocked, good], 0, points, 0.0, BIN)
    assert plan.grasp_index == 1
    assert len(plan.failed_grasps) == 1 and "approach" in plan.failed_grasps[0]
    with pytest.raises(PlanningFailed) as info:
        planner.plan(home, [blocked, blocked], 0, points, 0.0, BIN)
    failures = info.value.evidence["failures"]
    assert len(failures) == 2 and all("goal configuration is in collision" in f for f in failures)


def test_unknown_object_is_not_found(setup):
    """Asking to pick an object without points raises NotFound listing the known ids."""
    robot, planner, home, points = setup
    with pytest.raises(NotFound) as info:
        planner.plan(home, [top_down_grasp(robot, [0.5, 0.0, 0.03])], 42, points, 0.0, BIN)
    assert info.value.evidence["known"] == sorted(points)


def test_plan_to_named_pose(setup):
    """plan_to returns one timed move from the start to the goal configuration."""
    _robot, planner, home, points = setup
    goal = home.copy()
    goal[0] = -0.8
    segment = planner.plan_to(home, goal, points, 0.0, BIN)
    assert segment.name == "move" and segment.gripper_after == "none"
    assert np.allclose(segment.q_rad[0], home) and np.allclose(segment.q_rad[-1], goal)
    assert segment.times_s[-1] > 0.0


DEMO_BIN = ([0.35, -0.64, -0.12], [0.32, 0.30], 0.20)  # the demo cell's deeper bin [m]
TURNED_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # closing along x


def _solid_box(lo, hi, step_m: float = 0.01) -> np.ndarray:
    """Points filling the axis-aligned box `lo`..`hi` [m] on a `step_m` grid, (N, 3)."""
    axes = [np.arange(a, b + 1e-9, step_m) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _grasp_at(robot, R, tcp_xyz):
    """(T_world_hand, q_grasp, None, width_m) with the TCP at `tcp_xyz` [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(tcp_xyz) - robot.spec.hand.tcp_offset_m * R[:, 2]
    return T, solve_ik_multi(robot, T, seeds_toward(robot, T[:3, 3])), None, 0.08


def test_lift_clears_the_neighbours_beside(setup):
    """A 16 cm box between two as tall, 5 mm away, is lifted until its bottom clears their
    tops by the carry clearance; the old fixed 15 cm lift left it between them."""
    robot, planner, home, _ = setup
    points = {
        1: _solid_box([0.475, -0.025, 0.0], [0.525, 0.025, 0.16]),
        2: _solid_box([0.475, 0.03, 0.0], [0.525, 0.08, 0.16]),
        3: _solid_box([0.475, -0.08, 0.0], [0.525, -0.03, 0.16]),
    }
    grasp = _grasp_at(robot, TURNED_DOWN, [0.5, 0.0, 0.147])
    plan = planner.plan(home, [grasp], 1, points, 0.0, DEMO_BIN)
    cfg = planner.config
    lift_m = fk_hand(robot, plan.segments[2].q_rad[-1])[2, 3] - grasp[0][2, 3]
    assert lift_m >= 0.16 + cfg.margin_m + cfg.attached_radius_m  # bottom (z = 0) over tops
    assert lift_m <= cfg.max_lift_height_m + 2e-3
    with pytest.raises(PlanningFailed) as info:  # the fixed 15 cm lift of before
        PickPlanner(robot, PickConfig(max_lift_height_m=0.15)).plan(
            home, [grasp], 1, points, 0.0, DEMO_BIN
        )
    assert "deposition: start configuration is in collision" in info.value.evidence["failures"][0]


def test_unreachable_least_filled_spot_is_passed_over(setup):
    """When the emptiest part of the bin reaches into its far corner, out of reach at the
    place height, the deposit goes to the reachable part of that empty floor instead."""
    robot, planner, home, points = setup
    contents = _solid_box([0.19, -0.79, -0.12], [0.51, -0.49, -0.04], step_m=0.02)
    empty = (contents[:, 0] > 0.31) & (contents[:, 1] < -0.60)
    scene = {**points, 9: contents[~empty]}
    plan = planner.plan(home, [top_down_grasp(robot, [0.5, 0.0, 0.03])], 0, scene, 0.0, DEMO_BIN)
    T_release = fk_hand(robot, plan.segments[3].q_rad[-1])
    assert T_release[0, 3] > 0.31 and T_release[1, 3] < -0.60  # over the empty floor
    assert np.hypot(T_release[0, 3] - 0.43, T_release[1, 3] + 0.715) > 0.03  # not the corner
    hang_m = 0.03 + robot.spec.hand.tcp_offset_m + planner.config.attached_radius_m
    assert T_release[2, 3] - hang_m < DEMO_BIN[0][2] + DEMO_BIN[2]  # lowered below the walls


def test_move_from_a_start_in_contact_first_raises_the_hand(setup):
    """A move whose start touches points (fingers among bin contents) escapes straight up."""
    robot, planner, home, _ = setup
    hand = fk_hand(robot, home)
    below = hand[:3, 3] + hand[:3, :3] @ np.array([0.0, 0.0, 0.11])  # at the finger tips
    grid = np.stack(np.meshgrid(np.linspace(-0.03, 0.03, 7), np.linspace(-0.03, 0.03, 7)), -1)
    points = np.column_stack([grid.reshape(-1, 2) + below[:2], np.full(49, below[2])])
    goal = home.copy()
    goal[0] += 0.6
    seg = planner.plan_to(home, goal, {9: points}, table_z=0.0)
    hand_m = np.array([fk_hand(robot, q)[:3, 3] for q in seg.q_rad])
    first = hand_m[: np.argmax(hand_m[:, 2] > hand_m[0, 2] + 0.01) + 1]  # the first 1 cm up
    assert len(first) > 1 and np.all(np.diff(first[:, 2]) > 0)  # it goes up first
    assert np.allclose(seg.q_rad[-1], goal)


def test_carrying_is_slower_than_moving_empty(setup):
    """The carry speed factor stretches extraction and deposition, not the approach."""
    robot, _, home, points = setup
    grasp = top_down_grasp(robot, [0.5, 0.0, 0.03])
    slow = PickPlanner(robot, PickConfig(carry_speed_factor=0.5)).plan(
        home, [grasp], 0, points, 0.0, BIN
    )
    fast = PickPlanner(robot, PickConfig(carry_speed_factor=1.0)).plan(
        home, [grasp], 0, points, 0.0, BIN
    )
    slow_s, fast_s = ({s.name: s.times_s[-1] for s in p.segments} for p in (slow, fast))
    # Half the limits: x sqrt(2) where acceleration binds, x 2^(1/3) = 1.26 where jerk does.
    assert slow_s["extraction"] > 1.2 * fast_s["extraction"]
    assert slow_s["approach"] == pytest.approx(fast_s["approach"])
