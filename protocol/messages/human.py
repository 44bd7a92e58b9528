"""HUMAN policy messages: the question a person at the console answers, and the answer.

The HUMAN policy (``policy/human``) publishes a `HumanPrompt` on
``torc/<ns>/policy/human/prompt`` for every select request and waits for a `HumanAnswer`
on ``torc/<ns>/policy/human/answer``; ``torc/<ns>/policy/human/pending`` returns the open
prompt to a console that connects while the question is open.
"""

from __future__ import annotations

from protocol.codec import message
from protocol.messages.planner import BlockedBy, Candidate


@message("torc.HumanPrompt")
class HumanPrompt:
    """A select request as a person sees it: which object should the robot remove next?

    Attributes:
        prompt_id: names this question; an answer must repeat it.
        episode_id: the episode.
        step: pick index k, from 0.
        target_id: the target object (it has no valid grasp now, or nobody would be asked).
        target_description: the target's natural-language description.
        target_visible: whether perception sees the target.
        candidates: the objects with a valid grasp; only these are accepted as answers.
        blocked_by: grasp-blocked-by relations of the objects without a valid grasp.
        visible_ids: every visible object still on the table.
        labelled_png: the camera image, each segment outlined with its id drawn (PNG).
        labels_png: the segmentation label image (object id per pixel, 0 = background),
            a 16-bit greyscale PNG of the camera's size.
        deadline_unix_s: when the policy stops waiting (Unix time) [s].
    """

    prompt_id: str
    episode_id: str
    step: int
    target_id: int
    target_description: str
    target_visible: bool
    candidates: list[Candidate]
    blocked_by: list[BlockedBy]
    visible_ids: list[int]
    labelled_png: bytes
    labels_png: bytes
    deadline_unix_s: float


@message("torc.HumanPendingRequest")
class HumanPendingRequest:
    """Ask the HUMAN policy for its open prompt."""


@message("torc.HumanPending")
class HumanPending:
    """The HUMAN policy's open prompt, or None when no question is open."""

    prompt: HumanPrompt | None = None


@message("torc.HumanAnswer")
class HumanAnswer:
    """A person's choice for an open prompt.

    Attributes:
        prompt_id: the prompt answered.
        object_id: the object chosen (0 = background, refused like any non-candidate).
    """

    prompt_id: str
    object_id: int


@message("torc.HumanAnswerReply")
class HumanAnswerReply:
    """Whether the HUMAN policy took an answer.

    Attributes:
        accepted: True: the object is the policy's choice and the prompt is closed.
        reason: why it was refused, e.g. "object 5 has no valid grasp: blocked by object 3"
            (the prompt stays open); "" when accepted.
    """

    accepted: bool
    reason: str
