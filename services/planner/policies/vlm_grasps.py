"""VLM+GRASPS: the VLM picks the next object, told the grasp dependencies as sentences.

The paper's "Approach 4": the labelled image plus G(V, E) with E the "grasp blocked by"
edges, written as "Object 3 is blocked by object 5." or "Object 2 is graspable."; a choice
that is not graspable now is re-asked with the reason.

Run as ``python -m services.planner.policies.vlm_grasps [--fallback random]``.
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
from services.planner.policies.vlm_select import labelled_ids


class PickAnswer(msgspec.Struct, forbid_unknown_fields=True):
    """The answer of `prompts/vlm_grasps.v1.schema.json`."""

    pick: int
    reasoning: str


def grasp_sentences(request: m.SelectRequest) -> list[str]:
    """One sentence per graspable object and per "blocked by" edge, in object order.

    An object with neither a valid grasp nor a known blocker is said to have no valid grasp.
    """
    graspable = {c.object_id for c in request.candidates}
    blockers: dict[int, set[int]] = {}
    for e in request.blocked_by:
        if e.blocked != e.blocker and e.blocked not in graspable:
            blockers.setdefault(e.blocked, set()).add(e.blocker)
    out = []
    for oid in sorted({*labelled_ids(request), *blockers}):
        if oid in graspable:
            out.append(f"Object {oid} is graspable.")
        elif oid in blockers:
            out.extend(f"Object {oid} is blocked by object {b}." for b in sorted(blockers[oid]))
        else:
            out.append(f"Object {oid} has no valid grasp.")
    return out


def pick_problem(answer: PickAnswer, request: m.SelectRequest) -> str:
    """Why the answer's object cannot be picked now ("" if it can)."""
    graspable = sorted(c.object_id for c in request.candidates)
    if answer.pick in graspable:
        return ""
    if answer.pick not in labelled_ids(request):
        what = "is not one of the labelled objects"
    elif answer.pick == request.target_id:
        what = "is the target, which cannot be picked yet"
    else:
        what = "is not graspable now"
    return f"object {answer.pick} {what}; the graspable objects are {object_list(graspable)}"


class VlmGraspsPolicy(VlmPolicyService):
    """The hybrid policy of the paper's "Approach 4"."""

    policy = "vlm_grasps"
    prompt_name = "vlm_grasps.v1"

    def decide(self, request: m.SelectRequest, vlm: Consultation) -> Choice:
        user = self.prompt.fill(
            grasp_sentences="\n".join(grasp_sentences(request)),
            target_description=request.target_description,
            target_status=target_status(request),
        )
        answer = vlm.ask(user, PickAnswer, lambda a: pick_problem(a, request))
        return Choice(answer.pick, f"VLM pick {answer.pick}: {answer.reasoning}"[:500])


def build(args: argparse.Namespace) -> VlmGraspsPolicy:
    return VlmGraspsPolicy(args.instance, args.ns, config_from_args(args))


if __name__ == "__main__":
    sys.exit(service_main("torc VLM+GRASPS selection policy", build, add_vlm_args))
