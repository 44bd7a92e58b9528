"""VLM-FIXES-DG: the VLM corrects the "behind" candidates; DG-SELECT chooses on its graph.

The paper's "Approach 3": the labelled image plus the depth heuristic's "behind" relations
as a JSON array; the model answers the dependencies it sees ("below" or "behind"), the
dependency graph is built from them and the grasp-blocked-by edges
(`dg_select.relations_graph`), and the object is chosen as DG-SELECT chooses
(`dg_select.choice_on`). An answer naming an unknown object or relating an object to itself
is re-asked with the reason.

Run as ``python -m services.planner.policies.vlm_fixes_dg [--fallback dg_select]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Literal

import msgspec

from protocol import messages as m
from services.common.runtime import service_main
from services.planner.graph.relations import (
    Relation,
    RelationConfig,
    behind_relation,
    blocked_by_relations,
)
from services.planner.policies.base import Choice
from services.planner.policies.dg_select import DgSelectConfig, choice_on, relations_graph
from services.planner.policies.vlm_ask import Consultation, VlmPolicyConfig
from services.planner.policies.vlm_common import (
    VlmPolicyService,
    add_vlm_args,
    config_from_args,
    object_list,
    target_status,
)
from services.planner.policies.vlm_select import labelled_ids


class Dependency(msgspec.Struct, forbid_unknown_fields=True):
    """`object` is "below" or "behind" `of`: `of` must be removed first."""

    object: int
    relation: Literal["below", "behind"]
    of: int


class DependenciesAnswer(msgspec.Struct, forbid_unknown_fields=True):
    """The answer of `prompts/vlm_fixes_dg.v1.schema.json`."""

    dependencies: list[Dependency]
    reasoning: str


def behind_candidates(request: m.SelectRequest, config: RelationConfig) -> list[dict]:
    """The depth heuristic's "behind" relation of every boundary, as the prompt lists them."""
    out = []
    for boundary in request.boundaries:
        r = behind_relation(boundary, config)
        if r is not None:
            out.append({"object": r.v1, "relation": "behind", "of": r.v2})
    return out


def dependencies_problem(answer: DependenciesAnswer, request: m.SelectRequest) -> str:
    """What is wrong with the answer's dependencies ("" if nothing)."""
    drawn = set(labelled_ids(request)) | ({request.target_id} if request.target_visible else set())
    unknown = sorted({i for d in answer.dependencies for i in (d.object, d.of)} - drawn)
    selfish = sorted({d.object for d in answer.dependencies if d.object == d.of})
    problems = []
    if unknown:
        problems.append(
            f"objects {object_list(unknown)} are not labelled in the image "
            f"(the labelled objects are {object_list(sorted(drawn))})"
        )
    if selfish:
        problems.append(f"objects {object_list(selfish)} were related to themselves")
    return "; ".join(problems)


def answer_relations(answer: DependenciesAnswer, request: m.SelectRequest) -> list[Relation]:
    """The VLM's relations plus the grasp service's blocked-by relations."""
    candidate_ids = {c.object_id for c in request.candidates}
    return [
        *(Relation(d.relation, d.object, d.of) for d in answer.dependencies),
        *blocked_by_relations(request.blocked_by, candidate_ids),
    ]


class VlmFixesDgPolicy(VlmPolicyService):
    """The hybrid policy of the paper's "Approach 3".

    Args:
        instance: instance id.
        ns: the cell's namespace.
        config: VLM policy settings.
        dg: DG-SELECT settings for the candidates' heuristic and the graph step.
        client: the bus (normally given through `on_connect`).
    """

    policy = "vlm_fixes_dg"
    prompt_name = "vlm_fixes_dg.v1"

    def __init__(
        self,
        instance: str = "0",
        ns: str = "cell0",
        config: VlmPolicyConfig | None = None,
        dg: DgSelectConfig | None = None,
        client: object = None,
    ) -> None:
        super().__init__(instance, ns, config, client)
        self.dg = dg or DgSelectConfig()

    def decide(self, request: m.SelectRequest, vlm: Consultation) -> Choice:
        user = self.prompt.fill(
            target_description=request.target_description,
            target_status=target_status(request),
            object_ids=object_list(labelled_ids(request)),
            candidates=json.dumps(behind_candidates(request, self.dg.relations)),
        )
        answer = vlm.ask(user, DependenciesAnswer, lambda a: dependencies_problem(a, request))
        graph = relations_graph(answer_relations(answer, request), request, self.dg)
        choice = choice_on(graph, request, self.dg)
        n = len(answer.dependencies)
        rationale = f"{choice.rationale}; graph from {n} VLM dependencies: {answer.reasoning}"
        return Choice(choice.object_id, rationale[:500], choice.graph, choice.path)


def build(args: argparse.Namespace) -> VlmFixesDgPolicy:
    return VlmFixesDgPolicy(args.instance, args.ns, config_from_args(args))


if __name__ == "__main__":
    sys.exit(service_main("torc VLM-FIXES-DG selection policy", build, add_vlm_args))
