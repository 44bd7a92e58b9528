"""DG-SELECT: remove the sink of the dependency graph that the target's paths weigh most.

Relations come from perception's mask boundaries ("behind", "below") and the grasp
service's blocked grasps ("blocked_by"); `services.planner.graph` builds the paper's graph
from them and chooses. `decide` is the pure core; VLM-FIXES-DG reuses `relations_graph` and
`choice_on` with its own relations.

Time one decision with `time_decision(request)` (median wall time [s]); a dense 20-object
request is built in `tests/planner/test_dg_select.py`.

Run as ``python -m services.planner.policies.dg_select``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass, field

import networkx as nx

from protocol import messages as m
from services.common.runtime import service_main
from services.planner.graph.dependency import (
    Decision,
    GraphConfig,
    build_graph,
    describe,
    scoring_graph,
    select,
)
from services.planner.graph.paths import PathBudget, normalized_successors
from services.planner.graph.relations import Relation, RelationConfig, extract_relations
from services.planner.policies.base import Choice, PolicyService


@dataclass(frozen=True)
class DgSelectConfig:
    """DG-SELECT settings: relation thresholds, hidden-target edges, path-search bounds."""

    relations: RelationConfig = field(default_factory=RelationConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    budget: PathBudget = field(default_factory=PathBudget)


def relations_graph(
    relations: list[Relation], request: m.SelectRequest, config: DgSelectConfig | None = None
) -> nx.DiGraph:
    """The dependency graph of `relations` over a request's visible objects, candidates and
    target (VLM-FIXES-DG passes the VLM's relations)."""
    cfg = config or DgSelectConfig()
    objects = {*request.visible_ids, *(c.object_id for c in request.candidates)}
    return build_graph(
        relations,
        objects,
        request.target_id,
        request.target_visible,
        request.occlusion_m3,
        cfg.graph,
    )


def request_graph(request: m.SelectRequest, config: DgSelectConfig | None = None) -> nx.DiGraph:
    """The dependency graph of a selection request (visible objects, candidates, target)."""
    cfg = config or DgSelectConfig()
    return relations_graph(extract_relations(request, cfg.relations), request, cfg)


def _decide_on(graph: nx.DiGraph, request: m.SelectRequest, config: DgSelectConfig) -> Decision:
    candidates = {c.object_id: c.best_score for c in request.candidates}
    return select(graph, request.target_id, candidates, config.budget)


def decide(request: m.SelectRequest, config: DgSelectConfig | None = None) -> Decision:
    """DG-SELECT's choice for a request with at least one candidate.

    Raises:
        InvalidRequest: the request has no candidates.
    """
    cfg = config or DgSelectConfig()
    return _decide_on(request_graph(request, cfg), request, cfg)


def choice_on(
    graph: nx.DiGraph, request: m.SelectRequest, config: DgSelectConfig | None = None
) -> Choice:
    """DG-SELECT's choice on `graph` with the evidence the reply carries."""
    cfg = config or DgSelectConfig()
    decision = _decide_on(graph, request, cfg)
    scored = scoring_graph(graph, {c.object_id: c.best_score for c in request.candidates})
    return Choice(
        object_id=decision.object_id,
        rationale=describe(decision),
        graph=tuple(graph_edges(scored)),  # the edges the choice was made on
        path=decision.path,
    )


def graph_edges(graph: nx.DiGraph) -> list[m.GraphEdge]:
    """The graph's edges for the reply, weights normalised as the choice used them."""
    succ = normalized_successors(graph)
    return [
        m.GraphEdge(kind=graph.edges[u, v]["kind"], source=u, target=v, weight=w)
        for u in sorted(succ)
        for v, w in sorted(succ[u])
    ]


def time_decision(
    request: m.SelectRequest, config: DgSelectConfig | None = None, repeats: int = 20
) -> float:
    """Median wall time of one `decide` call over `repeats` calls [s]."""
    times = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        decide(request, config)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


class DgSelectPolicy(PolicyService):
    """The dependency-graph policy of the paper's "Approach 2".

    Args:
        instance: instance id.
        config: DG-SELECT settings.
    """

    policy = "dg_select"

    def __init__(self, instance: str = "0", config: DgSelectConfig | None = None) -> None:
        super().__init__(instance)
        self.config = config or DgSelectConfig()

    def choose(self, request: m.SelectRequest) -> Choice:
        return choice_on(request_graph(request, self.config), request, self.config)


def build(args: argparse.Namespace) -> DgSelectPolicy:
    return DgSelectPolicy(args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc DG-SELECT selection policy", build))
