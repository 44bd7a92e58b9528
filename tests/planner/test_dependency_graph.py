"""The DG-SELECT graph: edge priority and weights, and the sink chosen on hand-built graphs."""

from __future__ import annotations

import itertools
import math
import random

import networkx as nx
import pytest

from protocol.errors import InvalidRequest
from services.planner.graph.dependency import (
    GraphConfig,
    build_graph,
    describe,
    scoring_graph,
    select,
)
from services.planner.graph.paths import PathBudget, simple_path_sums
from services.planner.graph.relations import Relation

T = 99  # the target's id


def below(a, b):
    return Relation("below", a, b, points=60)


def behind(a, b):
    return Relation("behind", a, b, depth_gap_m=0.02)


def blocked(a, b, w):
    return Relation("blocked_by", a, b, weight=w)


def graph(relations, objects, volumes=None, visible=False, config=None):
    return build_graph(relations, objects, T, visible, volumes or {}, config)


def edges(g):
    return {(u, v): (d["kind"], pytest.approx(d["weight"])) for u, v, d in g.edges(data=True)}


def exact_sink_scores(g, source):
    """Brute force: sum of normalised path products over nx.all_simple_paths."""
    out = {}
    norm = {u: sum(d["weight"] for _, _, d in g.out_edges(u, data=True)) for u in g}
    for s in g:
        if s != source and g.out_degree(s) == 0:
            out[s] = sum(
                math.prod(g.edges[u, v]["weight"] / norm[u] for u, v in itertools.pairwise(p))
                for p in nx.all_simple_paths(g, source, s)
            )
    return out


# ---------------------------------------------------------------- construction


def test_a_node_with_a_below_edge_gets_no_blocked_by_or_behind_edges():
    """Object 1 is below 2 and 3, blocked by 4 and behind 5: only its two below edges stay."""
    rel = [behind(1, 5), blocked(1, 4, 1.0), below(1, 2), below(1, 3)]
    g = graph(rel, [1, 2, 3, 4, 5], visible=True)
    assert edges(g) == {(1, 2): ("below", 0.5), (1, 3): ("below", 0.5)}


def test_blocked_by_edges_only_where_no_below_and_before_behind():
    """Object 2 (no below) keeps its blocked-by weights as given and loses its behind edge."""
    rel = [blocked(2, 3, 0.6), blocked(2, 4, 0.3), behind(2, 5), below(1, 2), blocked(1, 3, 1.0)]
    g = graph(rel, [1, 2, 3, 4, 5], visible=True)
    assert edges(g) == {
        (1, 2): ("below", 1.0),
        (2, 3): ("blocked_by", 0.6),
        (2, 4): ("blocked_by", 0.3),
    }


def test_behind_edges_weigh_one_over_their_out_degree():
    """Object 1 behind 2, 3 and 4 gets three edges of weight 1/3; duplicates count once."""
    g = graph([behind(1, 2), behind(1, 3), behind(1, 4), behind(1, 4)], [1, 2, 3, 4], visible=True)
    assert edges(g) == {(1, v): ("behind", 1 / 3) for v in (2, 3, 4)}


def test_hidden_target_weights_follow_occlusion_volumes_and_sum_to_one():
    """The hidden target points at every object with occlusion volume, weights vol / sum."""
    g = graph([], [1, 2, 3], volumes={1: 3e-4, 2: 1e-4, 3: 0.0})
    assert g.nodes[T]["hidden"] is True
    assert edges(g) == {(T, 1): ("hidden_target", 0.75), (T, 2): ("hidden_target", 0.25)}
    assert sum(d["weight"] for _, _, d in g.out_edges(T, data=True)) == pytest.approx(1.0)
    g = graph([], [1, 2, 3], volumes={1: 3e-4, 2: 1e-4}, config=GraphConfig(min_occlusion_m3=2e-4))
    assert edges(g) == {(T, 1): ("hidden_target", 1.0)}


def test_relations_naming_unknown_objects_or_the_hidden_target_are_dropped():
    """Relations to objects not on the table or to the hidden target are dropped and counted."""
    g = graph([behind(1, 7), behind(T, 1), below(1, 2)], [1, 2])
    assert edges(g) == {(1, 2): ("below", 1.0)}
    assert g.graph["dropped"] == 2


def test_a_visible_target_is_an_ordinary_node():
    """A visible target keeps its own relations and no hidden-target edges."""
    g = graph([behind(T, 1)], [1, T], volumes={1: 1e-3}, visible=True)
    assert g.nodes[T]["hidden"] is False
    assert edges(g) == {(T, 1): ("behind", 1.0)}


def test_relations_towards_the_target_are_left_out_and_their_sources_stay_free():
    """A neighbour that looks behind the seen target gets no edge to it, so its own blocked-by
    or behind edges (or none: a sink) decide, and no cycle runs through the target."""
    rel = [blocked(T, 1, 0.5), blocked(T, 2, 0.5), behind(1, T), behind(2, T), behind(2, 3)]
    g = graph(rel, [1, 2, 3, T], visible=True)
    assert edges(g) == {
        (T, 1): ("blocked_by", 0.5),
        (T, 2): ("blocked_by", 0.5),
        (2, 3): ("behind", 1.0),
    }
    assert g.graph["into_target"] == 2
    d = select(g, T, {1: 0.5, 3: 0.5})
    assert d.sink_scores == {1: pytest.approx(0.5), 3: pytest.approx(0.5)}


# ---------------------------------------------------------------- selection


def test_a_chain_picks_its_end():
    """target -> 1 -> 2: the sink 2 is chosen with score 1 along the whole chain."""
    g = graph([behind(1, 2)], [1, 2], volumes={1: 1e-3})
    d = select(g, T, {1: 0.9, 2: 0.5})
    assert (d.object_id, d.score, d.path, d.fallback) == (2, pytest.approx(1.0), (T, 1, 2), "none")
    assert [(e.v1, e.v2, e.kind) for e in d.edges] == [(T, 1, "hidden_target"), (1, 2, "behind")]
    assert not d.truncated and d.unexplored_mass == 0.0


def test_two_paths_to_one_sink_add_up():
    """Sink 4 is reached through 1 and 2 (1/3 each), sink 3 directly (1/3): 4 wins 2/3."""
    rel = [behind(T, 1), behind(T, 2), behind(T, 3), behind(1, 4), behind(2, 4)]
    g = graph(rel, [1, 2, 3, 4, T], visible=True)
    d = select(g, T, {3: 0.9, 4: 0.1})
    assert d.object_id == 4
    assert dict(d.sink_scores) == {3: pytest.approx(1 / 3), 4: pytest.approx(2 / 3)}
    assert d.path_score == pytest.approx(1 / 3)


def test_sink_scores_of_an_acyclic_graph_sum_to_one():
    """With normalised weights the sink scores of a DAG are a distribution over sinks."""
    rel = [blocked(1, 2, 0.9), blocked(1, 3, 0.6), behind(2, 4), behind(2, 5), below(3, 5)]
    g = graph(rel, [1, 2, 3, 4, 5], volumes={1: 2e-4, 4: 1e-4})
    d = select(g, T, {4: 0.5, 5: 0.5})
    assert sum(d.sink_scores.values()) == pytest.approx(1.0)
    assert d.sink_scores == pytest.approx(exact_sink_scores(g, T))


def test_the_larger_occluder_of_a_hidden_target_goes_first():
    """Two free occluders with 9 and 1 cm³ of occlusion region: the 9 cm³ one, score 0.9."""
    g = graph([], [1, 2], volumes={1: 1e-6, 2: 9e-6})
    d = select(g, T, {1: 0.99, 2: 0.2})
    assert (d.object_id, d.score, d.target_hidden) == (2, pytest.approx(0.9), True)
    assert describe(d).startswith("sink 2 score 0.900 via target 99 (hidden) ->2 (hidden_target")


def test_only_candidates_are_chosen():
    """Sink 1 scores 0.8 but has no valid grasp: the candidate sink 2 (0.2) is chosen."""
    g = graph([], [1, 2], volumes={1: 8e-4, 2: 2e-4})
    assert select(g, T, {2: 0.5}).object_id == 2


def test_no_candidate_sink_falls_back_to_the_heaviest_reachable_candidate():
    """Candidates 1 and 2 each behind the other: no sink; the heavier reachable one is chosen
    (equal path sums here, so the larger occlusion volume decides)."""
    g = graph([behind(1, 2), behind(2, 1)], [1, 2], volumes={1: 7e-4, 2: 3e-4})
    d = select(g, T, {1: 0.1, 2: 0.9})
    assert (d.object_id, d.fallback, d.path) == (1, "reachable", (T, 1))


def test_a_candidate_does_not_wait_for_an_object_that_cannot_be_picked():
    """Candidate 1 looks behind 3, which has no grasp and is blocked by the far object 4:
    the edge 1 -> 3 is cut for scoring, so 1 keeps the target's path instead of 4."""
    g = graph([behind(1, 3), blocked(3, 4, 1.0)], [1, 3, 4], volumes={1: 1e-3})
    d = select(g, T, {1: 0.5, 4: 0.5})
    assert (d.object_id, d.fallback, d.path) == (1, "none", (T, 1))
    assert scoring_graph(g, {1: 0.5, 4: 0.5}).graph["cut"] == 1
    assert g.has_edge(1, 3)  # the graph itself (as drawn) keeps the relation


def test_unreachable_candidates_fall_back_to_occlusion_then_grasp_score():
    """The target reaches no candidate: largest occlusion volume, then best grasp score."""
    g = graph([], [1, 2, T], volumes={1: 1e-4, 2: 5e-4}, visible=True)
    d = select(g, T, {1: 0.9, 2: 0.1})
    assert (d.object_id, d.fallback, d.score, d.path) == (2, "occlusion", 0.0, ())
    g = graph([], [1, 2])  # hidden target, no occlusion volume anywhere: no edges at all
    d = select(g, T, {1: 0.4, 2: 0.8})
    assert (d.object_id, d.fallback) == (2, "grasp_score")
    assert "best grasp score 0.80" in describe(d)


def test_ties_go_to_occlusion_volume_then_grasp_score_then_smaller_id():
    """Equal scores: more occlusion volume wins, then the better grasp, then the smaller id."""
    g = graph([behind(1, 3), behind(1, 4)], [1, 3, 4], volumes={1: 1e-4, 3: 2e-4})
    assert select(g, T, {3: 0.1, 4: 0.9}).object_id == 3
    g = graph([behind(1, 3), behind(1, 4)], [1, 3, 4], volumes={1: 1e-4})
    assert select(g, T, {3: 0.1, 4: 0.9}).object_id == 4
    assert select(g, T, {3: 0.5, 4: 0.5}).object_id == 3


def test_a_two_cycle_is_summed_over_simple_paths_only():
    """1 below 2 and 2 blocked by 1 (0.5) and 3 (0.5): sink 3 scores 0.5, exactly."""
    g = graph([below(1, 2), blocked(2, 1, 0.5), blocked(2, 3, 0.5)], [1, 2, 3], {1: 1e-4})
    d = select(g, T, {3: 0.5})
    assert (d.object_id, d.score, d.path) == (3, pytest.approx(0.5), (T, 1, 2, 3))
    assert not d.truncated and d.unexplored_mass == 0.0


def dense_relations(n, seed):
    """Objects 1..n: sinks n-2..n behind no one, every other object behind each of them, and
    60 % of the other pairs related one way or the other (at random)."""
    rng = random.Random(seed)
    rel = []
    for a, b in itertools.combinations(range(1, n + 1), 2):
        if b > n - 3:
            if a <= n - 3:
                rel.append(behind(a, b))
        elif rng.random() < 0.6:
            rel.append(behind(a, b) if rng.random() < 0.5 else behind(b, a))
    return rel


def test_cyclic_sums_are_exact_within_budget_and_bounded_when_cut():
    """On a 9-object cyclic graph the sums equal brute force; cut short, the missing mass
    stays below the reported bound and every score is a lower bound."""
    g = graph(dense_relations(9, seed=3), range(1, 10), {i: i * 1e-4 for i in range(1, 10)})
    assert not nx.is_directed_acyclic_graph(g)
    exact = exact_sink_scores(g, T)
    full = simple_path_sums(g, T, PathBudget(max_expansions=10**6, min_path_mass=0.0))
    assert not full.truncated and full.unexplored_mass == 0.0
    assert {s: full.mass[s] for s in exact} == pytest.approx(exact)
    assert full.expansions > 40
    cut = simple_path_sums(g, T, PathBudget(max_expansions=20))
    assert cut.truncated and cut.expansions == 20
    assert all(cut.mass.get(s, 0.0) <= x + 1e-12 for s, x in exact.items())
    missing = sum(exact.values()) - sum(cut.mass.get(s, 0.0) for s in exact)
    assert 0.0 < missing <= cut.unexplored_mass + 1e-12


def test_a_dense_cyclic_20_object_graph_is_decided_quickly_and_honestly():
    """20 objects, ~100 edges and many cycles: the work stops at the expansion budget,
    truncation is reported, and a sink is still chosen (timings: benchmarks/dg_step.py)."""
    g = graph(dense_relations(20, seed=1), range(1, 21), {i: 1e-4 * i for i in range(1, 21)})
    assert len(list(itertools.islice(nx.simple_cycles(g), 50))) == 50
    d = select(g, T, {i: 0.5 for i in range(1, 21)})
    assert d.truncated and d.expansions == PathBudget().max_expansions
    assert d.object_id in (18, 19, 20) and d.score > 0.0 and d.fallback == "none"
    assert "truncated after 4000 expansions" in describe(d)


def test_select_rejects_no_candidates_and_a_missing_target():
    """An empty candidate map or a target that is not a node is an InvalidRequest."""
    g = graph([], [1])
    with pytest.raises(InvalidRequest):
        select(g, T, {})
    with pytest.raises(InvalidRequest):
        select(g, 12345, {1: 0.5})
