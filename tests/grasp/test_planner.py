"""GraspPlanner end to end on synthetic scenes (candidates, validation, relations)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from protocol.errors import InvalidRequest
from services.grasp.planner import STATUSES, GraspPlanner, GraspPlannerConfig
from services.robot.kinematics import fk_hand


@pytest.fixture(scope="module")
def planner(robot) -> GraspPlanner:
    """A planner with the default configuration."""
    return GraspPlanner(GraspPlannerConfig(), robot)


def test_isolated_box_gets_valid_top_down_grasps(planner, robot, make_scene) -> None:
    """A lone 5 x 5 x 10 cm box at (0.5, 0, 0.05) gets 10 valid grasps with IK, some top-down."""
    points, normals = make_scene([((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))])
    grasps = planner.plan(points, normals, 0.0, seed=0)[1]
    assert len(grasps.valid) == 10
    assert grasps.status_counts["valid"] >= 10
    assert sum(grasps.status_counts.values()) == grasps.n_candidates
    assert set(grasps.status_counts) == set(STATUSES)
    assert grasps.blocked_by == {}
    scores = [g.candidate.score for g in grasps.valid]
    assert scores == sorted(scores, reverse=True)
    assert any(g.T_world_hand[2, 2] < -0.95 for g in grasps.valid)
    for g in grasps.valid:
        for q, T in ((g.q_grasp_rad, g.T_world_hand), (g.q_pregrasp_rad, g.T_world_pregrasp)):
            T_q = fk_hand(robot, q)
            assert np.linalg.norm(T_q[:3, 3] - T[:3, 3]) < 1e-3  # IK tolerances [m], [rad]
            assert np.linalg.norm(pin.log3(T_q[:3, :3].T @ T[:3, :3])) < 1e-2
        assert g.candidate.width_m == pytest.approx(0.05, abs=2e-3)


def test_validation_stops_at_the_quota_with_the_same_answer(robot, make_scene) -> None:
    """Stopping at the 10th valid candidate gives the grasps, blocked-by edges and blocker
    sets that validating every candidate gives; the rest are counted as not checked."""
    points, normals = make_scene(
        [((0.05, 0.05, 0.10), (0.5, 0.0, 0.05)), ((0.05, 0.05, 0.10), (0.5, 0.06, 0.05))]
    )
    quota = GraspPlanner(GraspPlannerConfig(max_valid_per_object=10), robot)
    every = GraspPlanner(GraspPlannerConfig(max_valid_per_object=10_000), robot)
    a = quota.plan(points, normals, 0.0, seed=3)
    b = every.plan(points, normals, 0.0, seed=3)
    for oid in (1, 2):
        assert a[oid].status_counts["not_checked"] > 0
        assert b[oid].status_counts["not_checked"] == 0
        assert sum(a[oid].status_counts.values()) == a[oid].n_candidates == b[oid].n_candidates
        assert len(a[oid].valid) == 10 and len(b[oid].valid) > 10
        for ga, gb in zip(a[oid].valid, b[oid].valid[:10], strict=True):
            np.testing.assert_array_equal(ga.T_world_hand, gb.T_world_hand)
            np.testing.assert_array_equal(ga.q_grasp_rad, gb.q_grasp_rad)
        assert a[oid].blocked_by == b[oid].blocked_by == {}
        assert a[oid].blocker_sets == b[oid].blocker_sets == (frozenset(),)


def test_box_wider_than_the_gripper_has_no_valid_grasp(planner, make_scene) -> None:
    """A 12 cm cube fits no 8 cm opening: no candidate, no valid grasp, no relation."""
    points, normals = make_scene([((0.12, 0.12, 0.12), (0.5, 0.0, 0.06))])
    grasps = planner.plan(points, normals, 0.0, seed=0)[1]
    assert grasps.valid == [] and grasps.n_candidates == 0 and grasps.blocked_by == {}


def test_boxed_in_box_is_only_blocked_by_its_neighbours(planner, boxed_in) -> None:
    """A small box walled in 1 cm away has only blocked reachable grasps, blocked by the walls."""
    points, normals = boxed_in
    grasps = planner.plan(points, normals, 0.0, seed=0)[1]
    assert grasps.valid == [] and grasps.status_counts["valid"] == 0
    assert grasps.status_counts["blocked"] >= 10
    assert set(grasps.blocked_by) == {2, 3, 4, 5}
    assert all(0.0 < w <= 1.0 for w in grasps.blocked_by.values())
    # Every blocked grasp has at least one blocker, and no grasp touches all four walls.
    assert 1.0 <= sum(grasps.blocked_by.values()) < 4.0


def test_far_box_is_unreachable(planner, make_scene) -> None:
    """A box at x = 1.5 m gets no valid grasp; its geometry-clean candidates are unreachable."""
    points, normals = make_scene([((0.05, 0.05, 0.10), (1.5, 0.0, 0.05))])
    grasps = planner.plan(points, normals, 0.0, seed=0)[1]
    assert grasps.valid == []
    assert grasps.status_counts["unreachable"] > 0
    assert grasps.status_counts["blocked"] == 0 and grasps.blocked_by == {}


def test_same_seed_same_plan(planner, make_scene) -> None:
    """Two plans with the same inputs and seed agree grasp for grasp."""
    points, normals = make_scene([((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))], n=800)
    a = planner.plan(points, normals, 0.0, seed=3)[1]
    b = planner.plan(points, normals, 0.0, seed=3)[1]
    assert a.status_counts == b.status_counts
    assert all(
        np.array_equal(x.q_grasp_rad, y.q_grasp_rad) for x, y in zip(a.valid, b.valid, strict=True)
    )


def test_six_object_scene_gives_every_object_a_valid_grasp(planner, make_scene) -> None:
    """Six 2000-point objects all get an entry and a valid grasp (timings: benchmarks/)."""
    points, normals = make_scene(
        [
            ((0.05, 0.05, 0.10), (0.45, 0.0, 0.05)),
            ((0.04, 0.08, 0.06), (0.55, 0.15, 0.03)),
            ((0.06, 0.06, 0.04), (0.60, -0.15, 0.02)),
            ((0.03, 0.12, 0.03), (0.70, 0.05, 0.015)),
            ((0.05, 0.05, 0.05), (0.50, -0.30, 0.025)),
            ((0.07, 0.05, 0.15), (0.38, 0.22, 0.075)),
        ]
    )
    plan = planner.plan(points, normals, 0.0, seed=0)
    assert sorted(plan) == [1, 2, 3, 4, 5, 6]
    assert all(len(g.valid) > 0 for g in plan.values())


def test_mismatched_inputs_raise_invalid_request(planner) -> None:
    """Different ids in points and normals, bad shapes and ids < 1 are rejected."""
    pts = np.zeros((10, 3))
    with pytest.raises(InvalidRequest, match="same object ids"):
        planner.plan({1: pts}, {2: pts}, 0.0, seed=0)
    with pytest.raises(InvalidRequest, match=r"\(N, 3\)"):
        planner.plan({1: pts}, {1: np.zeros((10, 2))}, 0.0, seed=0)
    with pytest.raises(InvalidRequest, match="ids must be ints"):
        planner.plan({0: pts}, {0: pts}, 0.0, seed=0)


def test_single_view_box_gets_valid_top_down_grasps_of_its_true_width(
    planner, make_single_view
) -> None:
    """Top and camera-facing faces of a 5 x 8 x 12 cm box suffice: valid top-down, 5 cm wide."""
    points, normals = make_single_view([((0.05, 0.08, 0.12), (0.5, 0.1, 0.06))])
    grasps = planner.plan(points, normals, 0.0, seed=0)[1]
    assert len(grasps.valid) == 10 and grasps.blocked_by == {}
    best = grasps.valid[0]
    assert best.T_world_hand[2, 2] < -0.95
    assert abs(best.T_world_hand[0, 1]) > 0.95  # closing along the 5 cm side (world x)
    assert best.candidate.width_m == pytest.approx(0.05, abs=3e-3)


def test_single_view_box_wider_than_the_gripper_has_no_grasp(planner, make_single_view) -> None:
    """Seen from one side, a 12 cm cube still fits no 8 cm opening: no candidate at all."""
    points, normals = make_single_view([((0.12, 0.12, 0.12), (0.5, 0.0, 0.06))])
    grasps = planner.plan(points, normals, 0.0, seed=0)[1]
    assert grasps.valid == [] and grasps.n_candidates == 0 and grasps.blocked_by == {}


def test_single_view_walled_in_box_is_blocked_by_its_walls(planner, make_single_view) -> None:
    """A 4 cm box walled in left, right and behind, 1 cm away, seen through the open front."""
    x0, tall, wall, gap = 0.55, 0.15, 0.06, 0.01
    off = 0.02 + gap + wall / 2
    points, normals = make_single_view(
        [
            ((0.04, 0.04, 0.06), (x0, 0.0, 0.03)),
            ((wall, 0.04 + 2 * (gap + wall), tall), (x0 + off, 0.0, tall / 2)),
            ((0.04, wall, tall), (x0, off, tall / 2)),
            ((0.04, wall, tall), (x0, -off, tall / 2)),
        ]
    )
    assert set(points) == {1, 2, 3, 4}  # the target is visible through the front
    grasps = planner.plan(points, normals, 0.0, seed=0)[1]
    assert grasps.valid == [] and grasps.status_counts["blocked"] >= 10
    assert set(grasps.blocked_by) == {2, 3, 4}
    assert all(0.0 < w <= 1.0 for w in grasps.blocked_by.values())


def test_too_few_points_are_counted_not_grasped(planner, make_scene) -> None:
    """An object with a handful of points (an image-edge sliver) is skipped with a count."""
    points, normals = make_scene([((0.05, 0.05, 0.10), (0.5, 0.0, 0.05))])
    points[2] = np.array([[0.45, 0.2, 0.02], [0.45, 0.23, 0.02]])
    normals[2] = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    result = planner.plan(points, normals, 0.0, seed=0)
    sliver = result[2]
    assert sliver.valid == [] and sliver.n_candidates == 0 and sliver.blocked_by == {}
    assert sliver.status_counts["too_few_points"] == 1
    assert sum(sliver.status_counts.values()) == 1
    assert result[1].status_counts["too_few_points"] == 0 and len(result[1].valid) == 10


def _answers(plan):
    """Every field of a plan that a caller reads, arrays as bytes."""
    return {
        oid: (
            g.n_candidates,
            g.status_counts,
            g.blocked_by,
            g.blocker_sets,
            [(r.status, r.T_world_hand.tobytes(), r.q_grasp_rad.tobytes()) for r in g.valid],
        )
        for oid, g in plan.items()
    }


def test_a_later_request_reuses_unmoved_objects_work_and_answers_the_same(robot, make_scene):
    """After one object of three is removed, the next request (another seed, as the
    executive's next step sends) looks the others' shape-only candidates and IK solves up
    instead of recomputing them, and answers exactly what a fresh planner answers."""
    boxes = [
        ((0.05, 0.05, 0.10), (0.5, 0.0, 0.05)),
        ((0.05, 0.05, 0.10), (0.5, 0.06, 0.05)),
        ((0.06, 0.05, 0.08), (0.45, -0.12, 0.04)),
    ]
    points, normals = make_scene(boxes)
    warm = GraspPlanner(GraspPlannerConfig(), robot)
    warm.plan(points, normals, 0.0, seed=1)
    shape_hits, ik_hits = warm.shape_memo.hits, warm.ik_memo.hits
    rest = {oid: points[oid] for oid in (1, 3)}, {oid: normals[oid] for oid in (1, 3)}
    again = warm.plan(*rest, 0.0, seed=2)
    assert warm.shape_memo.hits == shape_hits + 2
    assert warm.ik_memo.hits > ik_hits
    assert _answers(again) == _answers(
        GraspPlanner(GraspPlannerConfig(), robot).plan(*rest, 0.0, seed=2)
    )
    remembered = [c for found in warm.shape_memo.values() for c in found]
    assert remembered and not any(c.T_world_hand.flags.writeable for c in remembered)
    with pytest.raises(ValueError):
        remembered[0].T_world_hand[0, 3] = 1.0  # read-only: no caller can change the memo
