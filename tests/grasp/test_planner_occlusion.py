"""The planner and the service with an occlusion volume; blocked-by only without valid grasps."""

from __future__ import annotations

import numpy as np
import pytest

from protocol import messages as m
from services.grasp.planner import GraspPlanner, GraspPlannerConfig
from services.grasp.service import GraspService

# The 1 cm gaps between the boxed-in target (4 x 4 x 6 cm at (0.55, 0, 0.03)) and each of
# its four 15 cm walls (ids 2 to 5), each hidden by the wall beside it, and the target's own
# hidden inside [m].
BOXED_IN_REGIONS = [
    ((0.57, -0.04, 0.0), (0.58, 0.04, 0.15), [2]),
    ((0.52, -0.04, 0.0), (0.53, 0.04, 0.15), [3]),
    ((0.53, 0.02, 0.0), (0.57, 0.03, 0.15), [4]),
    ((0.53, -0.03, 0.0), (0.57, -0.02, 0.15), [5]),
    ((0.535, -0.015, 0.005), (0.565, 0.015, 0.055), [1]),
]
# A shadow of object 2 all around the 5 x 5 x 10 cm target at (0.5, 0, 0.05), where every
# finger would descend, and the target's own hidden inside on top of it (later boxes win).
RING_REGIONS = [
    ((0.44, -0.07, 0.0), (0.56, 0.07, 0.12), [2]),
    ((0.48, -0.02, 0.0), (0.52, 0.02, 0.09), [1]),
]


@pytest.fixture(scope="module")
def planner(robot) -> GraspPlanner:
    """A planner with the default configuration."""
    return GraspPlanner(GraspPlannerConfig(), robot)


@pytest.fixture(scope="module")
def target_and_far_box(make_scene):
    """The 5 x 5 x 10 cm target (1) at (0.5, 0, 0.05) and a box (2) 30 cm to its side."""
    return make_scene(
        [((0.05, 0.05, 0.10), (0.5, 0.0, 0.05)), ((0.05, 0.05, 0.10), (0.5, 0.3, 0.05))]
    )


def test_boxed_in_object_is_blocked_by_exactly_its_neighbours(
    planner, boxed_in, make_region_volume
) -> None:
    """Walled in with the gaps hidden by the walls: no valid grasp, blocked by 2-5 only."""
    points, normals = boxed_in
    volume = make_region_volume(BOXED_IN_REGIONS)
    grasps = planner.plan(points, normals, 0.0, seed=0, only=[1], occlusion=volume)[1]
    assert grasps.valid == [] and grasps.status_counts["blocked"] >= 10
    assert set(grasps.blocked_by) == {2, 3, 4, 5}
    assert all(0.0 < w <= 1.0 for w in grasps.blocked_by.values())
    assert all(s <= {2, 3, 4, 5} for s in grasps.blocker_sets)


def test_no_occlusion_plans_as_before(planner, boxed_in) -> None:
    """occlusion=None gives the same plan as leaving the argument out."""
    points, normals = boxed_in
    a = planner.plan(points, normals, 0.0, seed=0, only=[1])
    b = planner.plan(points, normals, 0.0, seed=0, only=[1], occlusion=None)
    for oid in a:
        assert a[oid].status_counts == b[oid].status_counts
        assert a[oid].blocked_by == b[oid].blocked_by
        assert [g.candidate.score for g in a[oid].valid] == [
            g.candidate.score for g in b[oid].valid
        ]


def test_a_region_around_the_target_blocks_all_its_grasps(
    planner, target_and_far_box, make_region_volume
) -> None:
    """Object 2's shadow around the target: no valid grasp, blocked by 2 with weight 1."""
    points, normals = target_and_far_box
    free = planner.plan(points, normals, 0.0, seed=0, only=[1])[1]  # as the ORACLE calls it
    assert len(free.valid) == 10 and free.blocked_by == {}
    volume = make_region_volume(RING_REGIONS)
    shadowed = planner.plan(points, normals, 0.0, seed=0, only=[1], occlusion=volume)[1]
    assert shadowed.valid == [] and shadowed.blocked_by == {2: 1.0}
    assert shadowed.blocker_sets == (frozenset({2}),)


def test_object_with_a_valid_grasp_reports_no_blocked_by(planner, make_scene) -> None:
    """A neighbour 1 cm beside the target blocks some grasps, others stay valid: no edge."""
    points, normals = make_scene(
        [((0.05, 0.05, 0.10), (0.5, 0.0, 0.05)), ((0.05, 0.05, 0.10), (0.5, 0.06, 0.05))]
    )
    grasps = planner.plan(points, normals, 0.0, seed=0, only=[1])[1]
    assert grasps.valid and grasps.status_counts["blocked"] > 0
    assert grasps.blocked_by == {}
    assert grasps.blocker_sets == (frozenset(),)


def _request(points, normals, occlusion) -> m.GraspRequest:
    objects = [
        m.ObjectSegment(
            object_id=oid,
            pixel_count=len(points[oid]),
            bbox_px=(0, 0, 1, 1),
            points_world=points[oid].astype(np.float32),
            normals_world=normals[oid].astype(np.float32),
            centroid_world=tuple(float(c) for c in points[oid].mean(axis=0)),
        )
        for oid in sorted(points)
    ]
    scene = m.SceneState(
        stamp_s=0.0,
        objects=objects,
        labels=np.zeros((2, 2), np.int32),
        target_id=1,
        target_visible=True,
        camera_position_world=(-0.25, 0.0, 0.9),
        occlusion=occlusion,
    )
    return m.GraspRequest(scene=scene, table_z_m=0.0, seed=0)


def test_service_passes_the_scenes_occlusion_to_the_planner(
    target_and_far_box, make_region_volume
) -> None:
    """The reply names the shadow's owner for the target, and nothing for graspable 2."""
    points, normals = target_and_far_box
    service = GraspService()
    reply = service.plan(_request(points, normals, make_region_volume(RING_REGIONS)))
    target, other = reply.for_object(1), reply.for_object(2)
    assert target.grasps == [] and target.blocked_by == {2: 1.0}
    assert other.grasps and other.blocked_by == {}
    plain = service.plan(_request(points, normals, None)).for_object(1)
    assert plain.grasps and plain.blocked_by == {}
