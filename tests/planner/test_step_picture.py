"""What a step picture says (services/planner/step_picture.py): the choices of text, outline
and markers, tested on the pure functions that make them rather than on pixels."""

from __future__ import annotations

import numpy as np

from protocol import messages as m
from services.planner.step_picture import (
    CHOSEN_RGB,
    DIRECT,
    DIRECT_TEXT,
    GRASPABLE_RGB,
    IN_BIN_RGB,
    TARGET_RGB,
    TCP_OFFSET_M,
    UNPLANNABLE_RGB,
    StepView,
    chooser_text,
    draw_step,
    footer_lines,
    grasp_pixels,
    header_badge,
    label_text,
    outline,
    step_view,
)
from tests.protocol.samples import bin_spec, grasp, segment

NAMES = {1: "small_red_mug", 2: "front_cereal_box", 3: "left_tea_box", 7: "green_can"}


def _info() -> m.EpisodeInfo:
    return m.EpisodeInfo(scene="s", target_id=1, target_description="the mug", object_names=NAMES,
                         table_z_m=0.0, bin=bin_spec(), observe_q_rad=np.zeros(7),
                         initial_state_hash="")  # fmt: skip


def _scene(visible: bool) -> m.SceneState:
    return m.SceneState(stamp_s=0.0, objects=[segment(i) for i in (1, 2, 3, 7)],
                        labels=np.zeros((4, 4), np.int32), target_id=1, target_visible=visible,
                        camera_position_world=(0.0, 0.0, 1.0))  # fmt: skip


def _plan(graspable: set[int]) -> m.GraspPlan:
    objects = [
        m.ObjectGrasps(object_id=i, grasps=[grasp()] if i in graspable else [], n_candidates=1,
                       rejected={}, blocked_by={})
        for i in (1, 2, 3, 7)
    ]  # fmt: skip
    return m.GraspPlan(objects=objects, elapsed_s=0.0)


def _record(object_id: int, policy: str, outcome="picked", detail="", disturbed=(), drops=0):
    return m.StepRecord(step=3, policy=policy, object_id=object_id,
                        object_name=NAMES.get(object_id, ""), grasp_score=0.9, outcome=outcome,
                        detail=detail, picks=4, drops=drops, target_visible=False, service_s={},
                        step_s=1.0, disturbed_ids=list(disturbed))  # fmt: skip


def _view(**kw) -> StepView:
    reply = m.SelectReply(object_id=7, policy="dg_select", rationale="sink 7")
    args = dict(info=_info(), scene=_scene(False), plan=_plan({2, 7}), reply=reply,
                record=_record(7, "dg_select", detail="sink 7"), in_bin=[3])  # fmt: skip
    return step_view(**(args | kw))


def test_title_names_the_object_not_a_pick() -> None:
    """The title reads "step 3: object 7 (green_can)", never "pick 7"."""
    view = _view()
    assert view.title == "step 3: object 7 (green_can)"
    assert "pick" not in view.title


def test_direct_pick_of_the_target_says_so_not_the_active_policy() -> None:
    """The executive's own choice of a graspable target reads "target graspable: picked
    directly"; a policy's choice names that policy, and a VLM fallback names both."""
    direct = m.SelectReply(object_id=1, policy=DIRECT, rationale=DIRECT_TEXT)
    view = _view(reply=direct, record=_record(1, DIRECT, "picked_target", DIRECT_TEXT))
    assert view.chooser == DIRECT_TEXT == "target graspable: picked directly"
    assert "random" not in view.chooser
    assert chooser_text(m.SelectReply(object_id=2, policy="random", rationale="")) == (
        "policy random"
    )
    fell_back = m.SelectReply(object_id=2, policy="vlm_select", rationale="", fallback="random")
    assert chooser_text(fell_back) == "policy vlm_select (VLM failed: fallback random chose)"
    assert not any(line.startswith("why:") for line in footer_lines(view, 640))  # no repeat


def test_hidden_target_is_announced_and_a_visible_one_outlined() -> None:
    """ "TARGET HIDDEN" heads the picture exactly when perception does not see the target; a
    visible target is outlined in the target colour and labelled T<id>."""
    hidden, seen = _view(), _view(scene=_scene(True))
    assert header_badge(hidden) == "TARGET HIDDEN" and header_badge(seen) == ""
    assert outline(1, seen) == (TARGET_RGB, 2) and label_text(1, seen) == "T1"
    assert label_text(2, seen) == "2"


def test_outlines_mark_chosen_graspable_unplannable_and_binned_objects() -> None:
    """Chosen: thick white; valid grasp: green; no motion plan: orange; in the bin: grey,
    and an object in the bin is no longer counted graspable."""
    view = _view(plan=_plan({2, 3, 7}), unplannable=[2])
    assert view.graspable == {2, 7}  # 3 lies in the bin
    assert outline(7, view) == (CHOSEN_RGB, 3)
    assert outline(2, view) == (UNPLANNABLE_RGB, 2)
    assert outline(3, view)[0] == IN_BIN_RGB
    assert outline(2, _view())[0] == GRASPABLE_RGB
    unplanned_target = _view(unplannable=[1, 2])
    assert outline(1, unplanned_target) == (UNPLANNABLE_RGB, 2)
    assert "no motion plan, so not picked: T1, 2" in footer_lines(unplanned_target, 640)


def test_footer_gives_outcome_reason_and_the_bin_contents() -> None:
    """The footer lists the outcome with disturbances and drops, the reason and every object
    already in the bin by id and name; a long bin list wraps onto a second line."""
    record = _record(7, "dg_select", "dropped", "sink 7", disturbed=[2, 5], drops=1)
    lines = footer_lines(_view(record=record, in_bin=[3, 2]), 640)
    assert lines == [
        "outcome: dropped on the way to the bin; disturbed 2, 5; 1 dropped so far",
        "why: sink 7",
        "in bin before this step: 2 front_cereal_box, 3 left_tea_box",
    ]
    narrow = footer_lines(_view(in_bin=[2, 3, 7]), 480)
    assert narrow[-2:] == ["in bin before this step: 2 front_cereal_box, 3 left_tea_box,",
                           "    7 green_can"]  # fmt: skip
    assert footer_lines(_view(in_bin=[2, 3, 7]), 160)[-1].endswith(" ...")
    assert footer_lines(_view(in_bin=[]), 640)[-1] == "in bin before this step: (empty)"


def test_grasp_jaws_project_through_the_camera() -> None:
    """A grasp 1 m in front of an identity camera lands on the principal point, its jaws
    spread along the image axis of the hand's closing axis; behind the camera gives None."""
    camera = m.CameraInfo(K=np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]]),
                          T_world_camera=np.eye(4), width_px=100, height_px=80)  # fmt: skip
    T = np.eye(4)
    T[2, 3] = 1.0 - TCP_OFFSET_M  # fingertips at z = 1 m, closing along the camera's y
    g = m.Grasp(T_world_hand=T, width_m=0.08, score=1.0, q_rad=np.zeros(7),
                q_pregrasp_rad=np.zeros(7))  # fmt: skip
    centre, a, b = grasp_pixels(g, camera)
    assert centre == (50, 40) and a == (50, 45) and b == (50, 35)  # (0.04 + 0.01) m * 100 px
    T[2, 3] = -1.0
    assert grasp_pixels(g, camera) is None


def test_picture_keeps_the_image_and_adds_a_footer() -> None:
    """The picture is the camera image's width, taller by the footer only."""
    view = _view()
    labels = np.zeros((48, 64), np.int32)
    labels[10:20, 10:20], labels[30:40, 30:40] = 7, 3
    picture = draw_step(np.zeros((48, 64, 3), np.uint8), labels, view)
    assert picture.shape[1] == 64 and picture.shape[0] > 48
    assert picture.dtype == np.uint8
