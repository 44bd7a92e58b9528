"""VLM-FIXES-DG: the VLM's dependencies become the graph DG-SELECT chooses on."""

from __future__ import annotations

import json

from protocol import messages as m
from services.planner.graph.relations import Relation
from services.planner.policies.dg_select import DgSelectPolicy, choice_on, relations_graph
from services.planner.policies.vlm_fixes_dg import VlmFixesDgPolicy
from tests.planner.test_dg_select import boundary, side
from tests.planner.vlm_doubles import DirectBusForTests, ScriptedGatewayForTests, select_request


def deps(*triples, reasoning="seen") -> str:
    return json.dumps(
        {
            "dependencies": [{"object": a, "relation": r, "of": b} for a, r, b in triples],
            "reasoning": reasoning,
        }
    )


def policy(script):
    gw = ScriptedGatewayForTests(script)
    return VlmFixesDgPolicy("0", "c0", client=DirectBusForTests("c0", gw)), gw


def hand_made():
    """Visible target 9, candidates 1 and 2; the depth heuristic says 9 behind 1."""
    return select_request(
        candidates=(1, 2), visible=(1, 2, 3), target_visible=True,
        boundaries=[boundary(side(9, 1.05), side(1, 1.00)), boundary(side(3, 1.1), side(2, 1.0))],
    )  # fmt: skip


def test_graph_is_built_from_the_answer_and_chosen_as_dg_select():
    """The VLM says 9 lies below 2 (not behind 1): object 2 is chosen, as DG-SELECT would on
    the same relations, and the reply carries that graph."""
    req = hand_made()
    p, _ = policy([deps((9, "below", 2), (3, "behind", 2))])
    reply = p.select(req)
    expected = choice_on(
        relations_graph([Relation("below", 9, 2), Relation("behind", 3, 2)], req), req
    )
    assert reply.object_id == expected.object_id == 2
    assert reply.path == list(expected.path) == [9, 2]
    assert {(e.kind, e.source, e.target) for e in reply.graph} == {
        ("below", 9, 2),
        ("behind", 3, 2),
    }
    assert "graph from 2 VLM dependencies: seen" in reply.rationale
    # the heuristic's own graph picks 1 (9 behind 1): the VLM's correction changed the choice
    assert DgSelectPolicy().select(req).object_id == 1


def test_prompt_lists_the_behind_candidates_as_json():
    """The candidates are the depth heuristic's "behind" relations, as a JSON array."""
    p, gw = policy([deps((9, "behind", 1))])
    p.select(hand_made())
    user = gw.requests[0].user
    start = user.index("[{")
    listed = json.loads(user[start : user.index("]", start) + 1])
    assert listed == [
        {"object": 9, "relation": "behind", "of": 1},
        {"object": 3, "relation": "behind", "of": 2},
    ]


def test_unknown_or_self_relations_are_reasked():
    """Dependencies naming an unlabelled object or an object and itself are re-asked."""
    p, gw = policy([deps((5, "behind", 1), (2, "below", 2)), deps((9, "behind", 1))])
    reply = p.select(hand_made())
    assert reply.object_id == 1 and reply.vlm.calls == 2
    follow_up = gw.requests[1].user
    assert "objects 5 are not labelled in the image" in follow_up
    assert "objects 2 were related to themselves" in follow_up


def test_grasp_blocked_edges_stay_in_the_graph():
    """The grasp service's blocked-by relations join the VLM's (they are not heuristics)."""
    req = select_request(
        candidates=(1, 2), visible=(1, 2, 3), target_visible=True,
        blocked=[m.BlockedBy(blocked=9, blocker=2, weight=1.0)],
    )  # fmt: skip
    p, _ = policy([deps()])
    reply = p.select(req)
    assert reply.object_id == 2 and ("blocked_by", 9, 2) in {
        (e.kind, e.source, e.target) for e in reply.graph
    }
