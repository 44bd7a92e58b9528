"""The dependency graph drawn on step pictures (services/planner/graph_overlay.py)."""

from __future__ import annotations

import numpy as np

from protocol import messages as m
from services.planner.graph_overlay import KIND_RGB, PANEL_PX, draw_graph


def test_edges_are_drawn_in_their_kinds_colour_with_a_panel() -> None:
    """The picture gains the legend panel; each edge kind's colour appears on the image."""
    labels = np.zeros((120, 160), np.int32)
    labels[20:40, 20:40] = 1
    labels[70:100, 100:140] = 2
    img = np.zeros((120, 160, 3), np.uint8)
    edges = [
        m.GraphEdge(kind="behind", source=1, target=2, weight=1.0),
        m.GraphEdge(kind="hidden_target", source=9, target=1, weight=1.0),
    ]
    out = draw_graph(img, labels, edges, target_id=9, path=[9, 1])
    assert out.shape == (120, 160 + PANEL_PX, 3)
    picture = out[:, :160].reshape(-1, 3).astype(float)

    def drawn(kind: str) -> bool:  # anti-aliased lines: near the colour, not exactly it
        return bool(np.any(np.linalg.norm(picture - KIND_RGB[kind], axis=1) < 60))

    assert drawn("behind") and drawn("hidden_target") and not drawn("below")
