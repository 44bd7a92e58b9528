"""Grasp-blocked-by weights from validation results."""

from __future__ import annotations

import numpy as np
import pytest

from services.grasp.candidates import Candidate
from services.grasp.relations import blocked_by_weights, blocker_sets, grasp_blocked_by
from services.grasp.validate import GraspResult

_CANDIDATE = Candidate(np.eye(4), 0.05, 0.5, np.zeros((2, 3)))


def _result(status: str, blocking: tuple[int, ...] = ()) -> GraspResult:
    return GraspResult(_CANDIDATE, status, blocking, np.eye(4), np.eye(4))


def test_weight_is_share_of_reachable_blocked_grasps() -> None:
    """v2 blocks 3 of 4 blocked grasps (0.75), v3 blocks 2 (0.5); other statuses don't count."""
    results = [
        _result("blocked", (2,)),
        _result("blocked", (2, 3)),
        _result("blocked", (3,)),
        _result("blocked", (2,)),
        _result("valid"),
        _result("unreachable", (4,)),  # blocked but not IK-feasible: no relation
        _result("table_collision", (5,)),
    ]
    assert blocked_by_weights(results) == {2: pytest.approx(0.75), 3: pytest.approx(0.5)}


def test_duplicate_blocker_ids_count_once_per_grasp() -> None:
    """An id listed twice in one grasp still counts that grasp once."""
    assert blocked_by_weights([_result("blocked", (2, 2)), _result("blocked", (3,))]) == {
        2: 0.5,
        3: 0.5,
    }


def test_no_blocked_grasp_means_no_relation() -> None:
    """Only valid or rejected grasps give an empty relation map."""
    assert blocked_by_weights([_result("valid"), _result("unreachable", (2,))]) == {}
    assert blocked_by_weights([]) == {}


def test_blocker_sets_are_the_minimal_sets_of_reachable_grasps() -> None:
    """A valid grasp gives the empty set; supersets and unreachable grasps are dropped."""
    results = [
        _result("blocked", (2, 3)),
        _result("blocked", (2,)),
        _result("blocked", (4, 5)),
        _result("unreachable", (6,)),
    ]
    assert blocker_sets(results) == (frozenset({2}), frozenset({4, 5}))
    assert blocker_sets([*results, _result("valid")])[0] == frozenset()


def test_paper_edges_leave_out_objects_with_a_valid_grasp() -> None:
    """One valid grasp removes every blocked-by edge; without one the weights stay."""
    blocked = [_result("blocked", (2,)), _result("blocked", (2, 3))]
    assert grasp_blocked_by(blocked) == {2: 1.0, 3: 0.5}
    assert grasp_blocked_by([*blocked, _result("valid")]) == {}
    assert grasp_blocked_by(iter(blocked)) == {2: 1.0, 3: 0.5}  # any iterable
