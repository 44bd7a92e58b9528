"""The ORACLE (reference bound): optimal pick orders on hand-built scenes, and its service."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import InvalidRequest, PlanningFailed
from services.grasp.planner import GraspPlanner
from services.planner.labels_png import encode_labels
from services.planner.local_cell import LocalCell
from services.planner.policies.oracle import OraclePolicy, OracleSearch, reference_pick_count
from services.planner.policies.segment_truth import SegmentTruth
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


def test_with_perceptions_own_ids_it_answers_the_segment_of_the_object_it_chose():
    """Segments renumbered (object k -> segment 10 + k) and the front box cut in two (the
    larger piece 12, a sliver 30): the ORACLE answers segment 12 for object 2, and among
    other candidates a segment of one of their objects."""
    oracle = OraclePolicy("local")
    sim = SimService(SimConfig(scene="demo"))
    cell = LocalCell("local", [sim, oracle])
    oracle.on_connect(cell)
    truth = sim.observe(m.ObserveRequest()).segmentation
    labels = np.where(truth > 0, truth + 10, 0)
    rows, cols = np.nonzero(truth == 2)
    sliver = (truth == 2) & (np.arange(truth.shape[1])[None, :] <= cols.min() + 1)
    labels[sliver] = 30
    assert 0 < sliver.sum() < 0.5 * len(rows)
    segments = [12, 13, 14, 15, 16, 17, 30]
    request = dataclasses.replace(
        select_request(segments), target_id=11, labels_png=encode_labels(labels)
    )
    reply = oracle.select(request)
    assert reply.object_id == 12
    assert "segment 12 shows object 2" in reply.rationale
    other = oracle.select(dataclasses.replace(request, candidates=request.candidates[3:5]))
    assert other.object_id in (15, 16)


def test_a_target_no_longer_on_the_table_is_a_planning_failure_not_a_crash():
    """The simulator reports the target fallen: the ORACLE says so (PlanningFailed)."""
    oracle = OraclePolicy("local")
    cell = LocalCell("local", [SimService(SimConfig(scene="demo")), oracle])
    oracle.on_connect(cell)
    real = oracle._sim

    def target_fallen(endpoint, request, reply_type):
        reply = real(endpoint, request, reply_type)
        return dataclasses.replace(reply, dropped_ids=[1]) if reply_type is m.SimState else reply

    oracle._sim = target_fallen  # type: ignore[method-assign]
    with pytest.raises(PlanningFailed, match="target is not on the table"):
        oracle.select(select_request([2, 3]))


def test_segment_truth_names_each_segment_by_the_object_under_most_of_it():
    truth = np.array([[1, 1, 1, 2], [1, 1, 2, 2], [0, 0, 0, 0]])
    labels = np.array([[5, 5, 6, 6], [5, 5, 6, 6], [7, 7, 0, 0]])
    named = SegmentTruth.of(labels, truth)
    assert named.object_of == {5: 1, 6: 2} and named.overlap_px == {5: 4, 6: 3}
    assert named.segment_of(2, [5, 6, 7]) == 6 and named.segment_of(1, [6, 7]) is None
    with pytest.raises(InvalidRequest):
        SegmentTruth.of(labels[:2], truth)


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
