"""HUMAN: the executive's label image and timeout for it, and the policy's prompt/answer cycle."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import ConfigError, NotFound
from services.planner.config import Timeouts
from services.planner.labels_png import decode_labels
from services.planner.policies.human import MAX_TIMEOUT_S, HumanPolicy, refusal
from tests.planner.test_executive import ScriptedCell, run


class RecordingCellForTests(ScriptedCell):
    """Test double: the scripted cell, recording each select request and its timeout."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.selects: list[tuple[m.SelectRequest, float]] = []

    def call(self, key, request, reply_type, timeout_s):
        if key.endswith("/select"):
            self.selects.append((request, timeout_s))
        return super().call(key, request, reply_type, timeout_s)


def test_human_gets_the_label_image_and_a_longer_select_timeout():
    """HUMAN's select request carries the labels (lossless, the scene's ids) and the labelled
    image, and the executive waits `human_select_s` for it; RANDOM gets neither and 60 s."""
    cell = RecordingCellForTests([{2, 3}, {1, 3}], on_select=lambda r: 3)
    run(cell, policy="human")
    request, timeout_s = cell.selects[0]
    labels = decode_labels(request.labels_png)
    assert labels.shape == (48, 64) and labels.dtype == np.uint16  # samples.observation()
    assert request.labelled_png.startswith(b"\x89PNG")
    assert timeout_s == Timeouts().human_select_s > MAX_TIMEOUT_S
    plain = RecordingCellForTests([{2, 3}, {1, 3}], on_select=lambda r: 3)
    run(plain, policy="random")
    assert plain.selects[0][0].labels_png == b"" and plain.selects[0][1] == Timeouts().select_s


def _request() -> m.SelectRequest:
    return m.SelectRequest(
        episode_id="e", step=2, target_id=1, target_description="the mug", target_visible=False,
        candidates=[m.Candidate(object_id=3, name="can", best_score=0.4, n_grasps=2,
                                pixel_count=50)],
        visible_ids=[2, 3],
        blocked_by=[m.BlockedBy(blocked=2, blocker=3, weight=0.5),
                    m.BlockedBy(blocked=2, blocker=4, weight=1.0)],
        seed=0,
    )  # fmt: skip


class PublisherForTests:
    """Test double of the bus: keeps what the policy publishes."""

    def __init__(self) -> None:
        self.published: list[tuple[str, object]] = []
        self.event = threading.Event()

    def publish(self, key: str, msg: object) -> None:
        self.published.append((key, msg))
        self.event.set()


def test_a_refused_answer_keeps_the_prompt_open_and_a_candidate_is_the_reply():
    """select publishes a prompt; a blocked object is refused (heaviest blocker first), the
    prompt stays pending; a candidate ends select with that object; the prompt is then gone."""
    policy = HumanPolicy(timeout_s=10.0, ns="t")
    bus = PublisherForTests()
    policy.on_connect(bus)
    replies: list[m.SelectReply] = []
    worker = threading.Thread(target=lambda: replies.append(policy.select(_request())))
    worker.start()
    assert bus.event.wait(5.0)
    key, prompt = bus.published[0]
    assert key == "torc/t/policy/human/prompt" and isinstance(prompt, m.HumanPrompt)
    assert policy.pending(m.HumanPendingRequest()).prompt == prompt

    no = policy.answer(m.HumanAnswer(prompt_id=prompt.prompt_id, object_id=2))
    assert no == m.HumanAnswerReply(
        accepted=False, reason="object 2 has no valid grasp: blocked by object 4, object 3"
    )
    assert policy.pending(m.HumanPendingRequest()).prompt == prompt
    yes = policy.answer(m.HumanAnswer(prompt_id=prompt.prompt_id, object_id=3))
    worker.join(5.0)
    assert yes.accepted and [(r.object_id, r.policy) for r in replies] == [(3, "human")]
    assert policy.pending(m.HumanPendingRequest()).prompt is None
    with pytest.raises(NotFound):
        policy.answer(m.HumanAnswer(prompt_id=prompt.prompt_id, object_id=3))


def test_refusal_texts():
    """Background, objects not on the table and the target get their own reasons."""
    prompt = HumanPolicy(ns="t").prompt_for(_request())
    assert refusal(prompt, 3) == ""
    assert refusal(prompt, 0) == "that is the background, not an object"
    assert refusal(prompt, 9) == "object 9 is not on the table"


def test_timeout_longer_than_the_executive_waits_is_refused():
    """--timeout-s above what the executive waits is a config error naming the limit."""
    with pytest.raises(ConfigError, match=r"Timeouts\.human_select_s"):
        HumanPolicy(timeout_s=MAX_TIMEOUT_S + 1)
