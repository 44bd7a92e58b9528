"""What the executive does for VLM policies: the labelled image in, the VLM usage recorded."""

from __future__ import annotations

import cv2
import numpy as np

from protocol import messages as m
from protocol.errors import PlanningFailed
from tests.planner.test_executive import ScriptedCell, run

USAGE = m.VlmUsage(calls=2, input_tokens=300, output_tokens=40, latency_s=1.5, cost_usd=0.01,
                   backend="scripted-for-tests", model="m")  # fmt: skip


class VlmCellForTests(ScriptedCell):
    """Test double: the scripted cell whose policy replies carry VLM usage and a fallback."""

    def __init__(self, *args, fallback="", **kwargs):
        super().__init__(*args, **kwargs)
        self.requests: list[m.SelectRequest] = []
        self.fallback = fallback

    def call(self, key, request, reply_type, timeout_s):
        if key.endswith("/select"):
            self.requests.append(request)
            self.select_keys.append(key)
            chosen = self.on_select(request)
            return m.SelectReply(object_id=chosen, policy="vlm_grasps", rationale="r",
                                 vlm=USAGE, fallback=self.fallback)  # fmt: skip
        return super().call(key, request, reply_type, timeout_s)


def test_vlm_policy_gets_the_labelled_image_and_others_do_not():
    """Only policies in image_policies receive `labelled_png`, a PNG of the camera's size."""
    cell = VlmCellForTests([{2, 3}, {1, 3}], on_select=lambda r: 3)
    run(cell, policy="vlm_grasps")
    png = cell.requests[0].labelled_png
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (48, 64, 3)  # tests.protocol.samples.observation()
    plain = VlmCellForTests([{2, 3}, {1, 3}], on_select=lambda r: 3)
    run(plain, policy="random")
    assert plain.requests[0].labelled_png == b""


def test_vlm_usage_and_fallback_go_into_the_step_record():
    """The reply's VLM usage and fallback are copied into the step record."""
    cell = VlmCellForTests([{2, 3}, {1, 3}], on_select=lambda r: 3, fallback="random")
    _, result = run(cell, policy="vlm_grasps")
    first, second = result.steps
    assert first.vlm == USAGE and first.fallback == "random"
    assert second.policy == "target" and second.vlm == m.VlmUsage() and second.fallback == ""


def test_usage_of_every_choice_in_a_step_is_summed():
    """When motion planning rejects a choice and the policy is asked again, both count."""
    cell = VlmCellForTests([{2, 3}, {1, 3}], on_select=lambda r: r.candidates[0].object_id,
                           pick_fails={2})  # fmt: skip
    _, result = run(cell, policy="vlm_select")
    assert result.steps[0].object_id == 3
    assert result.steps[0].vlm.calls == 4 and result.steps[0].vlm.input_tokens == 600


def test_failed_vlm_choice_ends_the_episode_with_the_reason():
    """A VLM policy that cannot choose ends the step as failed, its reason in the detail."""
    why = PlanningFailed("vlm_select: 3 unusable answers: ['...']", vlm_calls=3)
    cell = ScriptedCell([{2, 3}], on_select=lambda r: why)
    _, result = run(cell, policy="vlm_select")
    assert result.reason == "step_failed" and "3 unusable answers" in result.detail
