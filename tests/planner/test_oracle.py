"""The ORACLE (reference bound): optimal pick orders on hand-built scenes, and its service."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from protocol import messages as m
from services.grasp.planner import GraspPlanner
from services.planner.local_cell import LocalCell
from services.planner.policies.oracle import OraclePolicy, OracleSearch, reference_pick_count
from services.sim.scene import BoxShape, ObjectSpec, Pose, Scene, TargetSpec, load_scene
from services.sim.service import SCENE_DIR, SimConfig, SimService

GREY = (0.5, 0.5, 0.5, 1.0)


@pytest.fixture(scope="module")
def planner():
    return GraspPlanner()


def box(oid: int, size, xyz, name: str = "") -> ObjectSpec:
    return ObjectSpec(oid, name or f"box_{oid}", BoxShape(size), Pose(xyz), 0.1, 0.8, GREY)


def scene_of(*objects: ObjectSpec, target: int = 1) -> Scene:
    demo = load_scene(SCENE_DIR / "demo.json")
    return dataclasses.replace(
        demo, name="hand_built", objects=objects, target=TargetSpec(target, "the target")
    )


def test_a_free_target_takes_one_pick(planner):
    """A lone small box with a neighbour 20 cm away is graspable now: order (target,)."""
    scene = scene_of(box(1, (0.04, 0.04, 0.06), (0.55, 0.0, 0.0)),
                     box(2, (0.05, 0.05, 0.15), (0.55, 0.2, 0.0)))  # fmt: skip
    search = OracleSearch(scene, planner)
    assert search.order(search.initial_poses()) == (1,)
    assert reference_pick_count(scene, planner) == 1


def test_an_object_stacked_on_the_target_goes_first(planner):
    """A flat wide target with a box resting on it: the top box, then the target."""
    scene = scene_of(box(1, (0.05, 0.16, 0.03), (0.55, 0.0, 0.0)),
                     box(2, (0.04, 0.04, 0.05), (0.55, 0.0, 0.03)))  # fmt: skip
    search = OracleSearch(scene, planner)
    assert search.order(search.initial_poses()) == (2, 1)


def test_a_target_hidden_behind_a_box_needs_the_box_removed(planner):
    """Graspable but unseen: a tall box between the camera and the target goes first."""
    scene = scene_of(box(1, (0.04, 0.04, 0.06), (0.62, 0.0, 0.0)),
                     box(2, (0.05, 0.12, 0.16), (0.52, 0.0, 0.0)))  # fmt: skip
    search = OracleSearch(scene, planner)
    assert search.visibility.occluders(search.initial_poses(), 1) == {2}
    assert search.order(search.initial_poses()) == (2, 1)


def test_the_demo_pocket_needs_the_front_box_and_both_side_boxes_removed(planner):
    """The demo's mug is hidden by the front box and its grasps blocked by the two tea
    boxes: all three go before it, 4 picks."""
    search = OracleSearch(load_scene(SCENE_DIR / "demo.json"), planner)
    order = search.order(search.initial_poses())
    assert order is not None and order[-1] == 1 and set(order[:-1]) == {2, 3, 4}


def test_moved_poses_change_the_order(planner):
    """With one tea box moved far away (as if picked) the front box and the other remain."""
    search = OracleSearch(load_scene(SCENE_DIR / "demo.json"), planner)
    poses = search.initial_poses()
    poses[3] = Pose((0.55, 0.35, 0.0)).matrix()
    assert search.order(poses) == (2, 4, 1)


def select_request(candidates: list[int]) -> m.SelectRequest:
    return m.SelectRequest(
        episode_id="e1", step=0, target_id=1, target_description="the small red mug",
        target_visible=False,
        candidates=[m.Candidate(object_id=i, name="", best_score=0.5, n_grasps=1, pixel_count=50)
                    for i in candidates],
        visible_ids=candidates, blocked_by=[], seed=0,
    )  # fmt: skip


def test_service_answers_the_first_object_of_an_optimal_order():
    """Over a local cell the ORACLE reads the simulator's state and scene file and answers
    the first of the optimal order; restricted to other candidates it answers one of them."""
    oracle = OraclePolicy("local")
    cell = LocalCell("local", [SimService(SimConfig(scene="demo")), oracle])
    oracle.on_connect(cell)
    reply = oracle.select(select_request([2, 3, 4, 5, 6, 7]))
    assert reply.object_id == 2 and reply.policy == "oracle"
    assert "reference bound" in reply.rationale and "[2, 3, 4, 1]" in reply.rationale
    other = oracle.select(select_request([5, 6]))
    assert other.object_id in (5, 6)


def test_unconnected_service_is_unavailable():
    """Without a bus client the ORACLE fails with a clear error, not a guess."""
    from protocol.errors import ServiceUnavailable

    with pytest.raises(ServiceUnavailable):
        OraclePolicy("local").select(select_request([2]))


def test_pose_matrix_round_trip():
    """Pose -> matrix -> Pose keeps position and orientation."""
    pose = Pose((0.1, -0.2, 0.3), (0.92387953, 0.0, 0.0, 0.38268343))
    back = Pose.from_matrix(pose.matrix())
    assert np.allclose(back.position_m, pose.position_m)
    assert np.allclose(back.quat_wxyz, pose.quat_wxyz, atol=1e-7)
