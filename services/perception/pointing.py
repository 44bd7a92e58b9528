"""The target by pointing: a VLM that answers with points (Gemini Robotics-ER) marks the
described object in the image, and the segment under the points is the target.

The question goes through the VLM gateway like the VLM policies' questions (its cache,
limits and accounting apply). Points follow the Robotics-ER convention, ``[y, x]``
normalised to 0-1000; an empty list says the object is not visible.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol import keys as K
from protocol import messages as m
from protocol.deadlines import deadline
from protocol.errors import ServiceUnavailable, VlmBadAnswer
from services.planner.overlay import png_bytes

SYSTEM = "You locate objects in images for a robot. Answer with JSON only."
PROMPT = (
    'Point to {description} in the image. Answer {{"points": [{{"point": [y, x], "label": '
    '"<name>"}}]}} with y and x normalised to 0-1000, one point on the object itself; '
    'answer {{"points": []}} when it is not visible.'
)
SCHEMA = json.dumps({
    "type": "object",
    "properties": {"points": {"type": "array", "maxItems": 10, "items": {
        "type": "object",
        "properties": {
            "point": {"type": "array", "items": {"type": "number", "minimum": 0,
                                                  "maximum": 1000},
                      "minItems": 2, "maxItems": 2},
            "label": {"type": "string"},
        },
        "required": ["point"],
    }}},
    "required": ["points"],
})  # fmt: skip
TRANSPORT_MARGIN_S = 2.0  # the gateway's own time beyond the provider's deadline
DEADLINE_MARGIN_S = 1.0  # left of the perceive request's budget to build the scene state


@dataclass(frozen=True)
class PointingConfig:
    """How perception asks for points.

    Attributes:
        deadline_s: the VLM's time for one answer, at most [s].
        model: the model to ask ("" = the gateway's default).
        window_px: a point counts for the segments within this many pixels of it (a point
            on an object's edge still names it).
    """

    deadline_s: float = 20.0
    model: str = ""
    window_px: int = 3


def parse_points(text: str, width: int, height: int) -> list[tuple[int, int]]:
    """The answer's points as (x, y) pixels.

    Raises:
        VlmBadAnswer: the answer is not the schema's JSON.
    """
    try:
        points = json.loads(text)["points"]
        out = []
        for p in points:
            y, x = (float(v) for v in p["point"])
            out.append((min(width - 1, round(x / 1000.0 * width)),
                        min(height - 1, round(y / 1000.0 * height))))  # fmt: skip
    except (ValueError, KeyError, TypeError) as exc:
        raise VlmBadAnswer(f"the pointing answer is not a list of points: {exc}",
                           problem="off_schema", text=text[:200]) from None  # fmt: skip
    return out


def target_at(
    points: list[tuple[int, int]], labels: np.ndarray, window_px: int
) -> tuple[int, float]:
    """The segment most points fall on (within `window_px`), and the share of points on it;
    (0, 0.0) when no point is on a segment."""
    h, w = labels.shape
    votes: dict[int, int] = {}
    for x, y in points:
        patch = labels[max(0, y - window_px) : min(h, y + window_px + 1),
                       max(0, x - window_px) : min(w, x + window_px + 1)]  # fmt: skip
        ids, counts = np.unique(patch[patch > 0], return_counts=True)
        if len(ids):
            hit = int(ids[np.argmax(counts)])
            votes[hit] = votes.get(hit, 0) + 1
    if not votes:
        return 0, 0.0
    best = max(votes, key=lambda k: (votes[k], -k))
    return best, votes[best] / len(points)


class Pointer:
    """Asks the cell's VLM gateway where the described object is.

    Args:
        config: deadline, model, window.
    """

    def __init__(self, config: PointingConfig | None = None) -> None:
        self.config = config or PointingConfig()
        self._client: Any = None
        self._key = ""

    def connect(self, client: Any, ns: str) -> None:
        self._client = client
        self._key = K.Keys(ns).endpoint(K.VLM, K.VLM_GENERATE)

    def point(self, rgb: np.ndarray, description: str, episode_id: str) -> list[tuple[int, int]]:
        """The VLM's points on `description` in `rgb`, as (x, y) pixels ([] = not visible).

        Raises:
            ServiceUnavailable: not connected, or no time left of the caller's budget.
            VlmBadAnswer, and the gateway's errors: the answer could not be had.
        """
        if self._client is None:
            raise ServiceUnavailable("perception is not connected to the bus, so no VLM gateway")
        left = deadline() - time.monotonic() - DEADLINE_MARGIN_S - TRANSPORT_MARGIN_S
        vlm_s = min(self.config.deadline_s, left)
        if vlm_s <= 0:
            raise ServiceUnavailable("no time left of the caller's budget to ask the VLM")
        request = m.VlmRequest(
            model=self.config.model, system=SYSTEM,
            user=PROMPT.format(description=description or "the target object"),
            images=[m.VlmImage(media_type="image/png", data=png_bytes(rgb))],
            response_schema=SCHEMA, temperature=0.0, deadline_s=vlm_s,
            episode_id=episode_id, purpose="perception: point to the target",
        )  # fmt: skip
        reply: m.VlmReply = self._client.call(self._key, request, m.VlmReply,
                                              vlm_s + TRANSPORT_MARGIN_S)  # fmt: skip
        h, w = rgb.shape[:2]
        return parse_points(reply.json or reply.text, w, h)
