"""What the executive tells a selection policy: candidates plus the scene's relation inputs.

Only objects still on the table take part: what lies in the bin is neither a candidate nor a
node of any policy's graph, and the relations that mention it are left out.
"""

from __future__ import annotations

from protocol import messages as m
from services.planner.episode import EpisodeState


def in_bin(st: EpisodeState, scene: m.SceneState) -> set[int]:
    """The objects in the bin, in the ids of `scene` (none when perception numbers the
    objects itself: the simulator's ids of what is in the bin name other segments, and
    perception does not see into the bin)."""
    return st.removed if scene.world_ids else set()


def names(info: m.EpisodeInfo, scene: m.SceneState) -> dict[int, str]:
    """Object id -> name, where the ids of `scene` are the scene file's (else none known)."""
    return info.object_names if scene.world_ids else {}


def candidates_of(
    info: m.EpisodeInfo, scene: m.SceneState, plan: m.GraspPlan, removed: set[int]
) -> list[m.Candidate]:
    """The objects with a valid grasp but the believed target, less `removed` (in the bin,
    or excluded)."""
    pixels = {o.object_id: o.pixel_count for o in scene.objects}
    known = names(info, scene)
    return [
        m.Candidate(
            object_id=g.object_id,
            name=known.get(g.object_id, ""),
            best_score=g.grasps[0].score,
            n_grasps=len(g.grasps),
            pixel_count=pixels.get(g.object_id, 0),
        )
        for g in plan.objects
        if g.grasps and g.object_id not in removed and g.object_id != scene.target_id
    ]


def select_request(
    st: EpisodeState,
    scene: m.SceneState,
    plan: m.GraspPlan,
    candidates: list[m.Candidate],
    labelled_png: bytes = b"",
) -> m.SelectRequest:
    """The request for step `len(st.steps)` of the episode in `st`.

    Args:
        st: the episode so far (objects in the bin are `st.removed`).
        scene: perception's scene state of this step.
        plan: the grasp plan of this step.
        candidates: the objects the policy may choose.
        labelled_png: the labelled camera image for policies that read it (else empty).
    """
    on_table = {o.object_id for o in scene.objects} - in_bin(st, scene)
    graspable = {g.object_id for g in plan.objects if g.grasps}
    blocked_by = [
        m.BlockedBy(blocked=g.object_id, blocker=b, weight=w)
        for g in plan.objects
        if g.object_id in on_table and g.object_id not in graspable  # paper: B only for v1
        for b, w in sorted(g.blocked_by.items())  # without a valid grasp
        if b in on_table
    ]
    region = scene.occlusion.region_m3 if scene.occlusion is not None else {}
    return m.SelectRequest(
        episode_id=st.request.episode_id,
        step=len(st.steps),
        target_id=scene.target_id,
        target_description=st.info.target_description,
        target_visible=scene.target_visible,
        candidates=candidates,
        visible_ids=sorted(on_table),
        blocked_by=blocked_by,
        seed=st.request.seed,
        boundaries=[
            b for b in scene.boundaries if b.a.object_id in on_table and b.b.object_id in on_table
        ],
        occlusion_m3={oid: v for oid, v in sorted(region.items()) if oid in on_table},
        labelled_png=labelled_png,
    )
