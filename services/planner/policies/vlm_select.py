"""VLM-SELECT: the VLM names the objects to remove from the labelled image alone.

The paper's "Approach 1": the model sees the camera image with every segment outlined and
its id drawn, plus the target's description, and answers the sequence of objects to remove;
only the first is executed. It does not know which objects have a valid grasp: a first
object that is unknown, the target, or not graspable is re-asked with the reason.

Run as ``python -m services.planner.policies.vlm_select [--fallback random]``.
"""

from __future__ import annotations

import argparse
import sys

import msgspec

from protocol import messages as m
from services.common.runtime import service_main
from services.planner.policies.base import Choice
from services.planner.policies.vlm_ask import Consultation
from services.planner.policies.vlm_common import (
    VlmPolicyService,
    add_vlm_args,
    config_from_args,
    object_list,
    target_status,
)


class SelectAnswer(msgspec.Struct, forbid_unknown_fields=True):
    """The answer of `prompts/vlm_select.v1.schema.json`."""

    objects_to_remove: list[int]
    reasoning: str


def labelled_ids(request: m.SelectRequest) -> list[int]:
    """The ids drawn in the labelled image: visible objects and candidates."""
    return sorted({*request.visible_ids, *(c.object_id for c in request.candidates)})


def first_problem(answer: SelectAnswer, request: m.SelectRequest) -> str:
    """Why the answer's first object cannot be removed now ("" if it can)."""
    if not answer.objects_to_remove:
        return "it listed no object to remove"
    first, drawn = answer.objects_to_remove[0], labelled_ids(request)
    if first not in drawn:
        return f"object {first} is not one of the labelled objects ({object_list(drawn)})"
    if first == request.target_id:
        return f"object {first} is the target, which cannot be picked yet; name one to remove"
    if first not in {c.object_id for c in request.candidates}:
        return f"object {first} cannot be grasped now; choose another object to remove first"
    return ""


class VlmSelectPolicy(VlmPolicyService):
    """The VLM-only policy of the paper's "Approach 1"."""

    policy = "vlm_select"
    prompt_name = "vlm_select.v1"

    def decide(self, request: m.SelectRequest, vlm: Consultation) -> Choice:
        user = self.prompt.fill(
            target_description=request.target_description,
            target_status=target_status(request),
            object_ids=object_list(labelled_ids(request)),
        )
        answer = vlm.ask(user, SelectAnswer, lambda a: first_problem(a, request))
        order = answer.objects_to_remove
        return Choice(order[0], f"VLM order {order}: {answer.reasoning}"[:500])


def build(args: argparse.Namespace) -> VlmSelectPolicy:
    return VlmSelectPolicy(args.instance, args.ns, config_from_args(args))


if __name__ == "__main__":
    sys.exit(service_main("torc VLM-SELECT selection policy", build, add_vlm_args))
