"""DG-SELECT as a policy service: requests in, a candidate, its graph and rationale out."""

from __future__ import annotations

import argparse
import itertools
import random

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import InvalidRequest
from services.planner.policies.dg_select import (
    DgSelectPolicy,
    build,
    decide,
    graph_edges,
    request_graph,
)

T = 9  # the target's id


def side(oid, depth, n=80, up=0):
    """A boundary side of `n` points; the first `up` face up, touch and lie below the other."""
    normal_z = np.zeros(n, np.float32)
    normal_z[:up] = 1.0
    return m.BoundarySide(
        object_id=oid,
        pixel_count=n,
        mean_depth_m=depth,
        normal_z=normal_z,
        gap_m=np.full(n, 0.005, np.float32),
        dz_m=np.full(n, -0.01, np.float32),
    )


def boundary(a, b):
    return m.Boundary(a=a, b=b) if a.object_id < b.object_id else m.Boundary(a=b, b=a)


def request(candidates, visible, boundaries=(), blocked=(), volumes=None, target_visible=False):
    return m.SelectRequest(
        episode_id="e", step=0, target_id=T, target_description="the red mug",
        target_visible=target_visible,
        candidates=[m.Candidate(object_id=i, name=f"o{i}", best_score=0.5, n_grasps=2,
                                pixel_count=400) for i in candidates],
        visible_ids=list(visible), blocked_by=list(blocked), seed=0,
        boundaries=list(boundaries), occlusion_m3=dict(volumes or {}),
    )  # fmt: skip


def scene():
    """Hidden target; 2 (8 cm³ occluded) behind 1; 3 (2 cm³) below 4; candidates 1, 2, 4."""
    return request(
        candidates=[1, 2, 4],
        visible=[1, 2, 3, 4],
        boundaries=[
            boundary(side(1, 1.00), side(2, 1.04)),
            boundary(side(3, 1.02, up=70), side(4, 1.00)),
        ],
        blocked=[m.BlockedBy(blocked=3, blocker=1, weight=1.0)],  # 3 has a below edge: unused
        volumes={1: 0.0, 2: 8e-6, 3: 2e-6, 4: 0.0},
    )


def test_the_reply_names_the_sink_its_path_and_the_deciding_edges():
    """Target -> 2 (0.8) -> 1 (behind) beats target -> 3 (0.2) -> 4 (below): 1 is chosen."""
    reply = DgSelectPolicy().select(scene())
    assert (reply.object_id, reply.policy, reply.path) == (1, "dg_select", [T, 2, 1])
    assert reply.rationale == (
        "sink 1 score 0.800 via target 9 (hidden) ->2 (hidden_target 0.80) ->1 (behind 1.00); "
        "2 sinks"
    )
    assert {(e.kind, e.source, e.target): e.weight for e in reply.graph} == {
        ("hidden_target", T, 2): pytest.approx(0.8),
        ("hidden_target", T, 3): pytest.approx(0.2),
        ("behind", 2, 1): 1.0,
        ("below", 3, 4): 1.0,
    }


def test_decide_matches_the_service_and_reports_sink_scores():
    """The pure `decide` gives the service's choice and both sinks' scores, exactly."""
    d = decide(scene())
    assert (d.object_id, d.fallback, d.truncated) == (1, "none", False)
    assert dict(d.sink_scores) == {1: pytest.approx(0.8), 4: pytest.approx(0.2)}
    assert [(e.v1, e.v2, e.kind) for e in d.edges] == [(T, 2, "hidden_target"), (2, 1, "behind")]


def test_a_visible_target_follows_its_blocked_grasps():
    """A visible target without a valid grasp, blocked 0.7 by 5 and 0.3 by 6: 5 goes first;
    blocked-by edges of candidates (5 by 6) are ignored."""
    blocked = [
        m.BlockedBy(blocked=T, blocker=5, weight=0.7),
        m.BlockedBy(blocked=T, blocker=6, weight=0.3),
        m.BlockedBy(blocked=5, blocker=6, weight=1.0),
    ]
    req = request([5, 6], [5, 6, T], blocked=blocked, target_visible=True)
    reply = DgSelectPolicy().select(req)
    assert (reply.object_id, reply.path) == (5, [T, 5])
    assert reply.rationale.startswith("sink 5 score 0.700 via target 9 ->5 (blocked_by 0.70)")
    assert request_graph(req).out_degree(5) == 0


def test_no_reachable_candidate_still_answers_a_candidate():
    """Nothing links the target to a candidate: the fallback picks the largest occluder."""
    req = request([1, 2], [1, 2, T], volumes={1: 1e-6, 2: 3e-6}, target_visible=True)
    reply = DgSelectPolicy().select(req)
    assert reply.object_id == 2 and reply.path == []
    assert "reaches no candidate" in reply.rationale


def test_empty_candidates_is_an_invalid_request():
    """A request without candidates is rejected with InvalidRequest, as by every policy."""
    with pytest.raises(InvalidRequest):
        DgSelectPolicy().select(request([], [1, 2]))


def test_policy_serves_under_its_own_key_and_builds_from_flags():
    """The service is policy/dg_select and `build` takes the common flags' instance."""
    policy = build(argparse.Namespace(instance="7"))
    assert (policy.name, policy.instance) == ("policy/dg_select", "7")


def dense_request(n=20, seed=0, points=120):
    """n objects, 60 % of the pairs adjacent with noisy depths (behind cycles), some below."""
    rng = random.Random(seed)
    base = {i: 1.0 + 0.01 * i for i in range(1, n + 1)}
    boundaries = []
    for a, b in itertools.combinations(range(1, n + 1), 2):
        if rng.random() < 0.6:
            up = points if rng.random() < 0.1 else 0
            da, db = base[a] + rng.gauss(0, 0.02), base[b] + rng.gauss(0, 0.02)
            boundaries.append(boundary(side(a, da, points, up=up), side(b, db, points)))
    volumes = {i: rng.uniform(0, 1e-5) for i in range(1, n + 1)}
    return request(list(range(1, n + 1)), list(range(1, n + 1)), boundaries, volumes=volumes)


def test_graph_edge_weights_are_normalised_per_source():
    """The reply's edge weights out of every node sum to 1."""
    edges = graph_edges(request_graph(dense_request()))
    totals: dict[int, float] = {}
    for e in edges:
        totals[e.source] = totals.get(e.source, 0.0) + e.weight
    assert totals and all(t == pytest.approx(1.0) for t in totals.values())


def test_a_dense_20_object_request_is_answered_with_a_path_from_the_target():
    """A 20-object request with ~115 boundaries and cyclic behind edges still answers a
    candidate reached from the target (its time: benchmarks/dg_step.py)."""
    req = dense_request()
    reply = DgSelectPolicy().select(req)
    assert reply.object_id in range(1, 21)
    assert reply.path[0] == T
