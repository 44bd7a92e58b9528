"""What the executive tells a policy (services/planner/select_request.py)."""

from __future__ import annotations

import numpy as np

from protocol import messages as m
from services.planner.episode import EpisodeState
from services.planner.select_request import candidates_of, select_request
from tests.protocol.samples import bin_spec, boundary, grasp, occlusion_volume, segment


def _state(removed: set[int]) -> EpisodeState:
    info = m.EpisodeInfo(scene="s", target_id=4, target_description="the mug",
                         object_names={1: "a", 2: "b", 3: "c", 4: "mug"}, table_z_m=0.0,
                         bin=bin_spec(), observe_q_rad=np.zeros(7))  # fmt: skip
    request = m.EpisodeRequest(scene="s", policy="dg_select", seed=3, max_picks=5, episode_id="e")
    return EpisodeState(request=request, info=info, removed=removed)


def _scene() -> m.SceneState:
    return m.SceneState(stamp_s=0.0, objects=[segment(i) for i in (1, 2, 3)],
                        labels=np.zeros((2, 2), np.int32), target_id=4, target_visible=False,
                        camera_position_world=(0.0, 0.0, 1.0), occlusion=occlusion_volume(),
                        boundaries=[boundary()])  # fmt: skip


def _plan() -> m.GraspPlan:
    def entry(oid: int, graspable: bool, blocked_by: dict[int, float]) -> m.ObjectGrasps:
        return m.ObjectGrasps(object_id=oid, grasps=[grasp()] if graspable else [],
                              n_candidates=3, rejected={}, blocked_by=blocked_by)  # fmt: skip

    return m.GraspPlan(
        objects=[entry(1, True, {2: 0.5}), entry(2, False, {1: 0.7, 3: 0.3}), entry(3, True, {})],
        elapsed_s=0.0,
    )


def test_objects_in_the_bin_take_no_part() -> None:
    """An object in the bin is no candidate, no node, and its relations are left out."""
    st, scene, plan = _state(removed={1}), _scene(), _plan()
    request = select_request(st, scene, plan, candidates_of(st.info, scene, plan, st.removed))
    assert [c.object_id for c in request.candidates] == [3]
    assert request.visible_ids == [2, 3]
    assert [(b.blocked, b.blocker) for b in request.blocked_by] == [(2, 3)]
    assert request.boundaries == []  # the sample boundary is between 1 and 2
    assert set(request.occlusion_m3) == {2}  # the sample volume's objects are 1 and 2


def test_blocked_by_only_for_objects_without_a_valid_grasp() -> None:
    """Paper: B holds edges of objects with no valid grasp; graspable objects' are dropped."""
    st, scene, plan = _state(removed=set()), _scene(), _plan()
    request = select_request(st, scene, plan, candidates_of(st.info, scene, plan, set()))
    assert [(b.blocked, b.blocker, b.weight) for b in request.blocked_by] == [
        (2, 1, 0.7),
        (2, 3, 0.3),
    ]
    assert [(b.a.object_id, b.b.object_id) for b in request.boundaries] == [(1, 2)]
    assert request.occlusion_m3 == scene.occlusion.region_m3
    assert request.seed == 3 and request.step == 0 and not request.target_visible
