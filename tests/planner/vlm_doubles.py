"""Test doubles for the VLM policies: a scripted gateway service and a direct in-process bus.

Their answers are scripted by the tests; nothing here is a model's answer or a result.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from protocol import codec
from protocol import keys as K
from protocol import messages as m
from protocol.errors import NotFound, TorcError
from services.common.service import Endpoint, Service
from services.planner.labelled_image import labelled_png

READY = {"backend": "scripted-for-tests", "model": "m", "ready": "yes", "why": ""}


class ScriptedGatewayForTests(Service):
    """Test double of the VLM gateway: answers `generate` from a script, records requests.

    Args:
        script: per request, in order: answer text (sent as `VlmReply.text` and, when it is
            JSON, as `json`) or a `TorcError` to raise.
        detail: its health detail.
    """

    name = K.VLM

    def __init__(self, script: list[str | TorcError], detail: dict[str, str] | None = None):
        super().__init__("scripted-for-tests")
        self.script = list(script)
        self.detail = dict(READY if detail is None else detail)
        self.requests: list[m.VlmRequest] = []

    def endpoints(self) -> list[Endpoint]:
        return [Endpoint(K.VLM_GENERATE, m.VlmRequest, self.generate)]

    def health_detail(self) -> dict[str, str]:
        return dict(self.detail)

    def generate(self, request: m.VlmRequest) -> m.VlmReply:
        self.requests.append(request)
        if not self.script:
            raise NotFound("the test's script has no more answers", asked=len(self.requests))
        item = self.script.pop(0)
        if isinstance(item, TorcError):
            raise item
        return m.VlmReply(
            text=item, json="", backend="scripted-for-tests", model="m", cached=False,
            input_tokens=100, output_tokens=10, latency_s=0.5, provider_latency_s=0.4,
            cost_usd=0.001,
        )  # fmt: skip


class DirectBusForTests:
    """Test double of the bus: routes `call` to in-process services, through the codec.

    A key no service serves raises `ServiceUnavailable` like the bus does.
    """

    def __init__(self, ns: str, *services: Service) -> None:
        keys = K.Keys(ns)
        self.handlers: dict[str, Any] = {}
        for service in services:
            for ep in [*service.endpoints(), Endpoint(K.HEALTH, m.HealthRequest, service.health)]:
                self.handlers[keys.endpoint(service.name, ep.name)] = ep.handler
        self.timeouts: list[float] = []

    def call(self, key: str, request: Any, reply_type: type, timeout_s: float) -> Any:
        from protocol.errors import ServiceUnavailable

        self.timeouts.append(timeout_s)
        if key not in self.handlers:
            raise ServiceUnavailable(f"no service answers {key}", key=key)
        wire_request = codec.decode(codec.encode(request), type(request))
        reply = self.handlers[key](wire_request)
        return codec.decode(codec.encode(reply), reply_type)


def scene_image(ids=(1, 2, 3, 4, 9), size=(120, 200)) -> tuple[np.ndarray, np.ndarray]:
    """A grey image and a label image with one 30x30 square per id, left to right."""
    h, w = size
    rgb = np.full((h, w, 3), 90, np.uint8)
    labels = np.zeros((h, w), np.int32)
    for n, oid in enumerate(ids):
        top, left = 20 + 50 * (n // 4), 10 + 48 * (n % 4)
        labels[top : top + 30, left : left + 30] = oid
    return rgb, labels


def select_request(
    candidates=(1, 2),
    visible=(1, 2, 3),
    blocked=(),
    boundaries=(),
    target=9,
    target_visible=False,
    volumes=None,
    image=True,
) -> m.SelectRequest:
    """A selection request with the labelled image of `scene_image` (a seen target is one of
    `visible_ids`, as the executive sends it)."""
    visible = tuple(sorted({*visible, *([target] if target_visible else [])}))
    png = labelled_png(*scene_image(visible)) if image else b""
    return m.SelectRequest(
        episode_id="e", step=1, target_id=target, target_description="the red mug",
        target_visible=target_visible,
        candidates=[m.Candidate(object_id=i, name=f"o{i}", best_score=0.5, n_grasps=2,
                                pixel_count=400) for i in candidates],
        visible_ids=sorted(visible), blocked_by=list(blocked), seed=3,
        boundaries=list(boundaries), occlusion_m3=dict(volumes or {}), labelled_png=png,
    )  # fmt: skip
