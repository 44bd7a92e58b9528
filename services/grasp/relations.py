"""Grasp-blocked-by relations between objects.

For object v1, only its reachable grasps (IK-feasible, table-clear) count. Among those that
are blocked, the weight of "v1 blocked by v2" is the share that v2 blocks. A grasp blocked by
two objects counts for both, so the weights of one object can sum to more than 1. As in the
paper, "edges where v1 has at least one valid, collision-free grasp are not included in B":
`grasp_blocked_by` reports none for such an object.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

from services.grasp.validate import GraspResult


def blocked_by_weights(results: Iterable[GraspResult]) -> dict[int, float]:
    """Weight in (0, 1] of each object that blocks some reachable grasp of one object.

    Args:
        results: validation results of one object's candidates (any statuses).

    Returns:
        Blocking object id -> share of the object's reachable blocked grasps it blocks,
        sorted by id; empty when no reachable grasp is blocked.
    """
    blocked = [r for r in results if r.status == "blocked"]
    if not blocked:
        return {}
    counts = Counter(oid for r in blocked for oid in set(r.blocking_ids))
    return {oid: counts[oid] / len(blocked) for oid in sorted(counts)}


def grasp_blocked_by(results: Iterable[GraspResult]) -> dict[int, float]:
    """The paper's blocked-by edges out of one object: `blocked_by_weights`, or none at all
    when some candidate is valid.

    Args:
        results: validation results of one object's candidates (any statuses).
    """
    results = list(results)
    if any(r.status == "valid" for r in results):
        return {}
    return blocked_by_weights(results)


def blocker_sets(results: Iterable[GraspResult]) -> tuple[frozenset[int], ...]:
    """The minimal sets of objects whose removal frees some reachable grasp of one object.

    Each reachable grasp (valid or blocked) contributes the set of objects in its hand volume;
    a valid grasp contributes the empty set. Sets that contain another set are dropped: the
    smaller one frees a grasp already. Sorted by size, then by ids.

    Args:
        results: validation results of one object's candidates (any statuses).
    """
    found = {frozenset(r.blocking_ids) for r in results if r.reachable}
    minimal = [s for s in found if not any(other < s for other in found)]
    return tuple(sorted(minimal, key=lambda s: (len(s), sorted(s))))
