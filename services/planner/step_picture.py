"""Step pictures that explain the decision on their own.

`step_view` chooses what one step's picture says (pure: no pixels, tested on its own);
`draw_step` draws it on the camera image. The header names the step, the chosen object and
who chose it (a policy, or the executive itself when the target had a valid grasp) and says
"TARGET HIDDEN" when perception does not see the target; the image outlines the target, the
objects with a valid grasp, the chosen object and its grasp (the jaws projected from the
grasp pose), and greys out what is already in the bin; the footer gives the outcome, the
reason, the bin's contents and a legend.
"""

from __future__ import annotations

import textwrap
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from protocol import messages as m
from services.planner.overlay import colour
from services.planner.segments import segments
from services.planner.select_request import names

DIRECT = "target"  # SelectReply.policy and StepRecord.policy when the executive picked the target
DIRECT_TEXT = "target graspable: picked directly"
TCP_OFFSET_M = 0.1034  # panda_hand -> fingertip centre along z (HandGeometry.tcp_offset_m)
JAW_MARGIN_M = 0.01  # the jaw marks sit this far outside the grasped width [m]
FONT = cv2.FONT_HERSHEY_SIMPLEX
HEADER_PX = 46  # header band drawn over the top of the image [px]
LINE_PX = 18  # footer line height [px]
# Colours (RGB) of the legend's entries.
GRASPABLE_RGB = (40, 230, 40)
CHOSEN_RGB = (255, 255, 255)
GRASP_RGB = (0, 230, 255)
TARGET_RGB = (255, 40, 255)
IN_BIN_RGB = (140, 140, 140)
UNPLANNABLE_RGB = (255, 150, 0)
HIDDEN_RGB = (255, 70, 70)
LEGEND = (
    ("valid grasp", GRASPABLE_RGB),
    ("chosen", CHOSEN_RGB),
    ("its grasp (jaws)", GRASP_RGB),
    ("target", TARGET_RGB),
    ("no motion plan", UNPLANNABLE_RGB),
    ("in bin", IN_BIN_RGB),
)
OUTCOME_TEXT = {
    "picked": "picked: in the bin",
    "picked_target": "target picked: in the bin, episode succeeds",
    "grasp_missed": "grasp missed: nothing held",
    "dropped": "dropped on the way to the bin",
    "failed": "execution failed",
}


@dataclass(frozen=True)
class StepView:
    """What one step picture shows; ids are object ids, pixels (u, v) from the top left.

    Attributes:
        title: header line, e.g. "step 3: object 7 (red_mug)".
        chooser: who chose, e.g. "policy dg_select" or `DIRECT_TEXT`.
        target_id: the target.
        target_visible: perception sees the target (else the header says "TARGET HIDDEN").
        chosen_id: the object picked in this step.
        graspable: objects on the table with a valid grasp.
        unplannable: objects chosen earlier in this step for which no motion was planned.
        in_bin: objects in the bin when the step began -> their names.
        outcome: what the step did, one line.
        reason: the chooser's rationale or the failure's reason ("" if none).
        grasp_px: the chosen grasp as (fingertip centre, jaw a, jaw b) [px]; None when it
            lies behind the camera.
    """

    title: str
    chooser: str
    target_id: int
    target_visible: bool
    chosen_id: int
    graspable: frozenset[int]
    unplannable: frozenset[int]
    in_bin: Mapping[int, str]
    outcome: str
    reason: str
    grasp_px: tuple[tuple[int, int], tuple[int, int], tuple[int, int]] | None


def chooser_text(reply: m.SelectReply) -> str:
    """Who chose: the executive itself (`DIRECT_TEXT`), a policy, or a policy's fallback."""
    if reply.policy == DIRECT:
        return DIRECT_TEXT
    if reply.fallback:
        return f"policy {reply.policy} (VLM failed: fallback {reply.fallback} chose)"
    return f"policy {reply.policy}"


def outcome_text(record: m.StepRecord) -> str:
    """The step's outcome in words, with the objects it disturbed and the drops so far."""
    text = OUTCOME_TEXT.get(record.outcome, record.outcome)
    if record.disturbed_ids:
        text += "; disturbed " + ", ".join(map(str, record.disturbed_ids))
    if record.drops:
        text += f"; {record.drops} dropped so far"
    return text


def grasp_pixels(
    grasp: m.Grasp, camera: m.CameraInfo
) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]] | None:
    """The fingertip centre and the two jaw marks of `grasp` in the image [px]; None when
    any of them lies behind the camera."""
    T = np.asarray(grasp.T_world_hand, float)
    centre = T[:3, 3] + TCP_OFFSET_M * T[:3, 2]
    half = (grasp.width_m / 2 + JAW_MARGIN_M) * T[:3, 1]  # y is the closing axis
    points = np.stack([centre, centre + half, centre - half])
    world_camera = np.linalg.inv(np.asarray(camera.T_world_camera, float))
    in_camera = points @ world_camera[:3, :3].T + world_camera[:3, 3]
    if np.any(in_camera[:, 2] <= 1e-6):
        return None
    uv = in_camera @ np.asarray(camera.K, float).T
    c, a, b = (np.rint(p[:2] / p[2]).astype(int).tolist() for p in uv)
    return (c[0], c[1]), (a[0], a[1]), (b[0], b[1])


def step_view(
    info: m.EpisodeInfo,
    scene: m.SceneState,
    plan: m.GraspPlan,
    reply: m.SelectReply,
    record: m.StepRecord,
    in_bin: Iterable[int],
    unplannable: Iterable[int] = (),
    grasp_px: tuple[tuple[int, int], tuple[int, int], tuple[int, int]] | None = None,
) -> StepView:
    """What the picture of one step shows.

    Args:
        info: the episode's scene (target, object names).
        scene: perception's state at the start of the step.
        plan: the step's grasp plan.
        reply: the choice (the executive's own when it picked the target directly).
        record: the step's record (outcome, detail, disturbances).
        in_bin: objects in the bin when the step began.
        unplannable: objects chosen earlier in the step whose motion planning failed.
        grasp_px: the chosen grasp in the image (see `grasp_pixels`).
    """
    bin_ids = set(in_bin)
    name = record.object_name  # the object the step moved, when the simulator says which
    return StepView(
        title=f"step {record.step}: object {record.object_id}" + (f" ({name})" if name else ""),
        chooser=chooser_text(reply),
        target_id=scene.target_id,
        target_visible=scene.target_visible,
        chosen_id=record.object_id,
        graspable=frozenset(set(plan.graspable_ids()) - bin_ids),
        unplannable=frozenset(unplannable),
        in_bin={i: names(info, scene).get(i, "") for i in sorted(bin_ids)},
        outcome=outcome_text(record),
        reason=record.detail,
        grasp_px=grasp_px,
    )


def header_badge(view: StepView) -> str:
    """The header's warning on the right: "TARGET HIDDEN" when perception does not see the
    target, else none ("")."""
    return "" if view.target_visible else "TARGET HIDDEN"


def label_text(object_id: int, view: StepView) -> str:
    """The label drawn on an object: "T<id>" for the target, else its id."""
    return f"T{object_id}" if object_id == view.target_id else str(object_id)


def outline(object_id: int, view: StepView) -> tuple[tuple[int, int, int], int]:
    """(colour, thickness [px]) of an object's outline; the first rule that holds wins:
    chosen, in the bin, no motion plan, target, valid grasp, other."""
    if object_id == view.chosen_id:
        return CHOSEN_RGB, 3
    if object_id in view.in_bin:
        return IN_BIN_RGB, 1
    if object_id in view.unplannable:
        return UNPLANNABLE_RGB, 2
    if object_id == view.target_id:
        return TARGET_RGB, 2
    if object_id in view.graspable:
        return GRASPABLE_RGB, 2
    return colour(object_id), 1


def footer_lines(view: StepView, width_px: int) -> list[str]:
    """The footer's text lines: the outcome, the reason, the objects without a motion plan
    and the bin's contents, each wrapped to `width_px` on at most two lines (" ..." ends a
    cut one)."""
    limit = max(16, width_px // 8)  # about 8 px per character at the footer's font scale
    bin_text = ", ".join(f"{i} {n}".strip() for i, n in view.in_bin.items()) or "(empty)"
    parts = [f"outcome: {view.outcome}"]
    if view.reason and view.reason != view.chooser:
        parts.append(f"why: {view.reason}")
    if view.unplannable:
        ids = ", ".join(label_text(i, view) for i in sorted(view.unplannable))
        parts.append(f"no motion plan, so not picked: {ids}")
    parts.append(f"in bin before this step: {bin_text}")
    return [
        line
        for part in parts
        for line in textwrap.wrap(
            part, limit, subsequent_indent="    ", max_lines=2, placeholder=" ..."
        )
    ]


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float, rgb, thick=1) -> None:
    cv2.putText(img, text, org, FONT, scale, (0, 0, 0), thick + 3, cv2.LINE_AA)
    cv2.putText(img, text, org, FONT, scale, rgb, thick, cv2.LINE_AA)


def draw_step(
    rgb: np.ndarray, labels: np.ndarray, view: StepView, alpha: float = 0.35
) -> np.ndarray:
    """The step picture: `rgb` (HxWx3 uint8) annotated from `labels` (HxW) and `view`, with a
    footer below it; returns (H + footer)xWx3 uint8."""
    w = labels.shape[1]
    img = rgb.astype(np.float32)  # a copy
    found = segments(labels)
    for seg in found:
        box, mask = img[seg.box], seg.mask
        if seg.object_id in view.in_bin:  # greyed out: desaturated and darkened
            box[mask] = 0.45 * box[mask].mean(axis=1, keepdims=True) + 40
        else:
            tint = alpha * np.array(colour(seg.object_id), np.float32)
            box[mask] = (1 - alpha) * box[mask] + tint
    out = np.ascontiguousarray(img.clip(0, 255).astype(np.uint8))
    for seg in found:
        oid = seg.object_id
        rgb_line, thick = outline(oid, view)
        cv2.drawContours(out, seg.contours(), -1, rgb_line, thick, cv2.LINE_AA)
        u, v_mid = seg.centre()
        text = label_text(oid, view)
        v = seg.top() - 6 if oid == view.chosen_id else v_mid + 6  # above: grasp
        org = (u - 5 * len(text), max(v, HEADER_PX + 16))
        fg = IN_BIN_RGB if oid in view.in_bin else (255, 255, 255)
        _text(out, text, org, 0.6, fg)
    if view.grasp_px is not None:
        centre, a, b = view.grasp_px
        cv2.line(out, a, b, GRASP_RGB, 2, cv2.LINE_AA)
        for jaw in (a, b):
            cv2.circle(out, jaw, 4, GRASP_RGB, -1, cv2.LINE_AA)
        cv2.drawMarker(out, centre, (0, 0, 0), cv2.MARKER_CROSS, 10, 2)
    band = out[:HEADER_PX].astype(np.float32)
    out[:HEADER_PX] = (0.25 * band).astype(np.uint8)
    _text(out, view.title, (6, 19), 0.6, (255, 255, 255))
    _text(out, view.chooser, (6, 39), 0.5, (255, 255, 255))
    if badge := header_badge(view):
        (tw, _), _ = cv2.getTextSize(badge, FONT, 0.6, 2)
        _text(out, badge, (w - tw - 8, 19), 0.6, HIDDEN_RGB, 2)
    return np.vstack([out, _footer(view, w)])


def _footer(view: StepView, w: int) -> np.ndarray:
    lines = footer_lines(view, w)
    panel = np.full(((len(lines) + 1) * LINE_PX + 8, w, 3), 24, np.uint8)
    for k, line in enumerate(lines):
        cv2.putText(panel, line, (6, 15 + k * LINE_PX), FONT, 0.45, (235, 235, 235), 1, cv2.LINE_AA)
    x, y = 6, 15 + len(lines) * LINE_PX
    for text, rgb in LEGEND:
        cv2.rectangle(panel, (x, y - 10), (x + 14, y), rgb, 2)
        cv2.putText(panel, text, (x + 19, y), FONT, 0.42, (235, 235, 235), 1, cv2.LINE_AA)
        x += 27 + cv2.getTextSize(text, FONT, 0.42, 1)[0][0]
    return panel
