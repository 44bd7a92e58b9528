"""The DG-SELECT dependency graph G(V, E) and the choice of the next object on it.

Nodes are the visible objects and the target; an edge `v1 -> v2` says v1 cannot be picked
before v2. Relations towards the target are left out (torc's reading: the scored paths start
at the target and picking it ends the episode, so "v1 waits for the target" only closes
cycles through it). Edges enter in the paper's order of priority ("Approach 2. DG-SELECT"): every
"below" edge; then "blocked_by" edges of objects that still have no outgoing edge; then
"behind" edges of objects that still have none. A target that is not visible gets a hidden
node, carrying the target's id, with a "hidden_target" edge to every object whose occlusion
region could hold it.

The choice is the sink (no outgoing edge) that maximises the sum over all simple paths from
the target's node to it of the product of the edge weights, each node's outgoing weights
normalised to sum to 1 (`paths.simple_path_sums`). Only candidates (objects with a valid
grasp) can be chosen, and the scores are computed on `scoring_graph`: a candidate's edges to
objects that cannot be picked now are cut (torc's reading, see there):

1. the candidate sink with the highest score;
2. if no candidate sink has a positive score: the reachable candidate (not a sink) with the
   highest path sum, fallback "reachable";
3. if the target reaches no candidate: the candidate with the largest occlusion volume,
   fallback "occlusion", or with no volume anywhere the best grasp score, "grasp_score".

Scores within a relative 1e-9 of each other tie; ties go to the larger occlusion volume,
then the better grasp score, then the smaller object id.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

import networkx as nx

from protocol.errors import ConfigError, InvalidRequest
from services.planner.graph.paths import PathBudget, normalized_successors, simple_path_sums
from services.planner.graph.relations import Relation

EdgeKind = Literal["below", "behind", "blocked_by", "hidden_target"]
Fallback = Literal["none", "reachable", "occlusion", "grasp_score"]
SCORE_REL_TOL = 1e-9  # scores this close are equal (float sums in different orders)


@dataclass(frozen=True)
class GraphConfig:
    """How the hidden target's node is connected."""

    # Objects whose occlusion region is at most this get no edge from the hidden target
    # [m³]; paper: an edge to "every segmented object", weight proportional to volume (0).
    min_occlusion_m3: float = 0.0

    def __post_init__(self) -> None:
        if not self.min_occlusion_m3 >= 0.0:
            raise ConfigError("min_occlusion_m3 must be >= 0", got=self.min_occlusion_m3)


@dataclass(frozen=True)
class Edge:
    """A graph edge as the choice used it: `weight` normalised over v1's outgoing edges."""

    v1: int
    v2: int
    kind: EdgeKind
    weight: float


@dataclass(frozen=True)
class Decision:
    """The chosen object and the evidence for it.

    Attributes:
        object_id: the chosen candidate.
        score: its sum over simple paths from the target (0 for fallbacks "occlusion" and
            "grasp_score").
        path: the heaviest path found from the target's node to it (empty if none).
        path_score: that path's product of normalised weights.
        edges: the edges of `path`, the ones that decided the choice.
        sink_scores: every sink the target reaches (the target excluded) -> its score.
        truncated: the enumeration inside cycles hit its bounds; scores are lower bounds.
        expansions: path prefixes expanded inside cycles.
        unexplored_mass: upper bound on the sink score the bounds left uncounted.
        fallback: "none" when a candidate sink was chosen, else which fallback chose.
        target_id: the target.
        target_hidden: the target's node is the hidden-target node.
        occlusion_m3: the chosen object's occlusion volume [m³].
        grasp_score: the chosen object's best grasp score.
    """

    object_id: int
    score: float
    path: tuple[int, ...]
    path_score: float
    edges: tuple[Edge, ...]
    sink_scores: Mapping[int, float]
    truncated: bool
    expansions: int
    unexplored_mass: float
    fallback: Fallback
    target_id: int
    target_hidden: bool
    occlusion_m3: float
    grasp_score: float


def _add_edges(graph: nx.DiGraph, relations: list[Relation], uniform: bool) -> None:
    """Add `relations` of one kind for nodes without an outgoing edge yet.

    Weights are 1 / out-degree when `uniform`, else the relation's weight; a pair given
    twice keeps one edge (the larger weight).
    """
    free = {n for n in graph if graph.out_degree(n) == 0}
    targets: dict[int, dict[int, Relation]] = {}
    for r in relations:
        if r.v1 in free:
            kept = targets.setdefault(r.v1, {}).get(r.v2)
            if kept is None or r.weight > kept.weight:
                targets[r.v1][r.v2] = r
    for v1, out in targets.items():
        for v2, r in sorted(out.items()):
            w = 1.0 / len(out) if uniform else float(r.weight)
            graph.add_edge(v1, v2, kind=r.kind, weight=w)


def build_graph(
    relations: Iterable[Relation],
    objects: Iterable[int],
    target_id: int,
    target_visible: bool,
    occlusion_m3: Mapping[int, float] | None = None,
    config: GraphConfig | None = None,
) -> nx.DiGraph:
    """The dependency graph over `objects` and the target, edges in priority order.

    Args:
        relations: pairwise relations (any order; self-relations are ignored).
        objects: the visible object ids.
        target_id: the target; its node is added even if `objects` lacks it.
        target_visible: False adds the target as a hidden node (attribute `hidden`) whose
            only edges go to the objects that may hide it; relations naming it are dropped.
        occlusion_m3: object id -> volume of its occlusion region [m³]; missing, negative
            or non-finite volumes count as 0.
        config: hidden-target settings.

    Returns:
        A DiGraph with node attributes `hidden`, `occlusion_m3` and edge attributes `kind`,
        `weight`; graph attributes `target`, `dropped` (relations naming unknown objects)
        and `into_target` (relations towards the target, left out).
    """
    cfg = config or GraphConfig()
    relations = list(relations)
    volume = {
        oid: float(v) for oid, v in (occlusion_m3 or {}).items() if math.isfinite(v) and v > 0.0
    }
    ids = set(objects) | {target_id} if target_visible else set(objects) - {target_id}
    graph = nx.DiGraph(target=target_id, dropped=0)
    for oid in sorted(ids):
        graph.add_node(oid, hidden=False, occlusion_m3=float(volume.get(oid, 0.0)))
    known = [r for r in relations if r.v1 in ids and r.v2 in ids and r.v1 != r.v2]
    graph.graph["dropped"] = sum(1 for r in relations if r.v1 != r.v2) - len(known)
    # The target's paths are the only ones scored, and picking the target ends the episode:
    # an edge into it ("x waits for the target") only closes cycles through it, which cut
    # every path via x (a neighbour that looks "behind" the seen target, say).
    graph.graph["into_target"] = sum(1 for r in known if r.v2 == target_id)
    known = [r for r in known if r.v2 != target_id]
    for kind in ("below", "blocked_by", "behind"):
        _add_edges(graph, [r for r in known if r.kind == kind], uniform=kind != "blocked_by")
    if not target_visible:
        graph.add_node(target_id, hidden=True, occlusion_m3=0.0)
        occluders = {
            oid: volume[oid] for oid in sorted(ids) if volume.get(oid, 0.0) > cfg.min_occlusion_m3
        }
        total = sum(occluders.values())
        for oid, v in occluders.items():
            graph.add_edge(target_id, oid, kind="hidden_target", weight=v / total)
    return graph


def _path_edges(graph: nx.DiGraph, path: tuple[int, ...]) -> tuple[Edge, ...]:
    succ = normalized_successors(graph)
    return tuple(
        Edge(u, v, graph.edges[u, v]["kind"], dict(succ[u])[v]) for u, v in itertools.pairwise(path)
    )


def scoring_graph(graph: nx.DiGraph, candidates: Mapping[int, float]) -> nx.DiGraph:
    """`graph` without the edges from a candidate to an object that is not one.

    A candidate has a valid, collision-free grasp: it can be picked now, so it does not wait
    for an object that cannot be ("v1 cannot be picked before v2" is then false for v1).
    Following such an edge would carry the candidate's share of the target's paths away
    from it, through chains of blocked objects, to sinks unrelated to the target. Edges
    between candidates (one behind another) stay: they order the pickable ones. Graph
    attribute `cut` counts the edges removed.
    """
    cut = [(u, v) for u, v in graph.edges if u in candidates and v not in candidates]
    out = graph.copy()
    out.remove_edges_from(cut)
    out.graph["cut"] = len(cut)
    return out


def select(
    graph: nx.DiGraph,
    target_id: int,
    candidates: Mapping[int, float],
    budget: PathBudget | None = None,
) -> Decision:
    """Choose the next object to pick on a dependency graph (see the module docstring).

    Args:
        graph: a graph from `build_graph` (or of the same shape).
        target_id: the target's node.
        candidates: candidate object id -> best grasp score; never empty.
        budget: bounds on the simple-path enumeration inside cycles.

    Raises:
        InvalidRequest: no candidates, or the target is not a node of `graph`.
    """
    if not candidates:
        raise InvalidRequest("no candidates to choose from", target=target_id)
    if target_id not in graph:
        raise InvalidRequest("target is not a graph node", target=target_id, nodes=sorted(graph))
    graph = scoring_graph(graph, candidates)
    sums = simple_path_sums(graph, target_id, budget)
    sink_scores = {
        v: x for v, x in sorted(sums.mass.items()) if v != target_id and graph.out_degree(v) == 0
    }

    def volume(v: int) -> float:
        return float(graph.nodes[v].get("occlusion_m3", 0.0)) if v in graph else 0.0

    def tie_key(v: int) -> tuple[float, float, int]:
        return volume(v), float(candidates[v]), -v

    fallback: Fallback = "none"
    pool = [v for v, x in sink_scores.items() if v in candidates and x > 0.0]
    if not pool:
        fallback = "reachable"
        pool = [v for v, x in sums.mass.items() if v in candidates and v != target_id and x > 0]
    if pool:
        top = max(sums.mass[v] for v in pool)
        chosen = max((v for v in pool if sums.mass[v] >= top * (1.0 - SCORE_REL_TOL)), key=tie_key)
        score = sums.mass[chosen]
    else:
        chosen = max(candidates, key=tie_key)
        fallback = "occlusion" if volume(chosen) > 0.0 else "grasp_score"
        score = 0.0
    path_score, path = sums.best.get(chosen, (0.0, ())) if score > 0.0 else (0.0, ())
    return Decision(
        object_id=chosen,
        score=score,
        path=path,
        path_score=path_score,
        edges=_path_edges(graph, path),
        sink_scores=sink_scores,
        truncated=sums.truncated,
        expansions=sums.expansions,
        unexplored_mass=sums.unexplored_mass,
        fallback=fallback,
        target_id=target_id,
        target_hidden=bool(graph.nodes[target_id].get("hidden", False)),
        occlusion_m3=volume(chosen),
        grasp_score=float(candidates[chosen]),
    )


def describe(decision: Decision) -> str:
    """One line for logs, e.g. "sink 4 score 0.620 via target 9 (hidden) ->7 (hidden_target
    0.55) ->4 (behind 1.00); 3 sinks"."""
    d = decision
    target = f"target {d.target_id}" + (" (hidden)" if d.target_hidden else "")
    hops = "".join(f" ->{e.v2} ({e.kind} {e.weight:.2f})" for e in d.edges)
    sinks = f"{len(d.sink_scores)} sink{'s' if len(d.sink_scores) != 1 else ''}"
    if d.fallback == "none":
        text = f"sink {d.object_id} score {d.score:.3f} via {target}{hops}; {sinks}"
    elif d.fallback == "reachable":
        text = (
            f"no candidate sink reachable ({sinks}); candidate {d.object_id} score "
            f"{d.score:.3f} via {target}{hops}"
        )
    elif d.fallback == "occlusion":
        text = (
            f"{target} reaches no candidate; candidate {d.object_id} has the largest "
            f"occlusion volume {d.occlusion_m3:.2e} m³"
        )
    else:
        text = (
            f"{target} reaches no candidate and no candidate occludes; candidate "
            f"{d.object_id} has the best grasp score {d.grasp_score:.2f}"
        )
    if d.truncated:
        text += (
            f"; cycles truncated after {d.expansions} expansions"
            f" (<= {d.unexplored_mass:.3f} unexplored)"
        )
    return text
