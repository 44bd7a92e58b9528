"""The dependency graph drawn on a step picture: arrows between objects, a legend panel.

Each edge v1 -> v2 ("v1 cannot be picked before v2") is an arrow from v1's mask centroid to
v2's, coloured by its relation; the edges of the deciding path are drawn thick. A hidden
target has no mask: its node, labelled "T?", sits above the objects that may hide it.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import cv2
import numpy as np

from protocol import messages as m
from services.planner.segments import segments

KIND_RGB: dict[str, tuple[int, int, int]] = {
    "below": (255, 80, 80),
    "behind": (80, 170, 255),
    "blocked_by": (255, 200, 40),
    "hidden_target": (200, 90, 255),
}
PANEL_PX = 240  # width of the legend panel beside the image [px]


def _centroids(labels: np.ndarray) -> dict[int, tuple[int, int]]:
    return {seg.object_id: seg.centre() for seg in segments(labels)}


def _hidden_node(
    where: dict[int, tuple[int, int]], edges: Sequence[m.GraphEdge], target_id: int, w: int
) -> tuple[int, int]:
    """Where to draw a hidden target: 60 px above the weighted mean of the objects that may
    hide it, kept inside the image."""
    out = [
        (where[e.target], e.weight)
        for e in edges
        if e.kind == "hidden_target" and e.source == target_id and e.target in where
    ]
    if not out:
        return w - 30, 46
    total = sum(wt for _, wt in out) or 1.0
    u = sum(p[0] * wt for p, wt in out) / total
    v = sum(p[1] * wt for p, wt in out) / total - 60
    return int(np.clip(u, 20, w - 20)), int(max(v, 46))


def draw_graph(
    img: np.ndarray,
    labels: np.ndarray,
    edges: Sequence[m.GraphEdge],
    target_id: int,
    path: Sequence[int] = (),
) -> np.ndarray:
    """`img` (an annotated RGB step picture) with the graph's arrows and a legend panel.

    Args:
        img: HxWx3 uint8 picture of the step (see `overlay.annotate`).
        labels: HxW label image the picture was drawn from.
        edges: the policy's dependency graph.
        target_id: the target (its node is drawn hidden when it has no mask).
        path: the deciding path from the target to the chosen object.

    Returns:
        Hx(W + PANEL_PX)x3 uint8 picture.
    """
    h, w = img.shape[:2]
    out = np.ascontiguousarray(img.copy())
    where = _centroids(labels)
    hidden_at = _hidden_node(where, edges, target_id, w)
    target_hidden = target_id not in where
    if target_hidden:
        where[target_id] = hidden_at
    on_path = set(itertools.pairwise(path))
    for e in sorted(edges, key=lambda e: (e.source, e.target) in on_path):
        if e.source not in where or e.target not in where:
            continue
        thick = 3 if (e.source, e.target) in on_path else 1
        cv2.arrowedLine(
            out, where[e.source], where[e.target], KIND_RGB[e.kind], thick, cv2.LINE_AA, 0, 0.04
        )
    if target_hidden:
        cv2.circle(out, hidden_at, 14, KIND_RGB["hidden_target"], 2, cv2.LINE_AA)
        cv2.putText(out, "T?", (hidden_at[0] - 11, hidden_at[1] + 5), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5, (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
    panel = np.full((h, PANEL_PX, 3), 24, np.uint8)
    y = 44
    for kind, rgb in KIND_RGB.items():
        n = sum(e.kind == kind for e in edges)
        cv2.line(panel, (10, y - 5), (40, y - 5), rgb, 3)
        cv2.putText(panel, f"{kind} ({n})", (48, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (230, 230, 230), 1, cv2.LINE_AA)  # fmt: skip
        y += 22
    if path:
        text = " -> ".join("T" if i == target_id else str(i) for i in path)
        cv2.putText(panel, "path: " + text, (10, y + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                    (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
        y += 30
    for e in sorted(edges, key=lambda e: -e.weight)[: max(0, (h - y) // 18)]:
        name = "T" if e.source == target_id else str(e.source)
        cv2.putText(panel, f"{name} -> {e.target}  {e.kind} {e.weight:.2f}", (10, y),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, KIND_RGB[e.kind], 1, cv2.LINE_AA)  # fmt: skip
        y += 18
    return np.hstack([out, panel])
