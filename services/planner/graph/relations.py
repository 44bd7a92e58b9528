"""Pairwise pick-order relations between objects, from perception's mask boundaries and grasps.

A relation `v1 -> v2` says that object v1 cannot be picked until v2 is (DG-SELECT, the
paper's "Approach 2"). Three kinds exist:

* "behind": along their shared boundary v1's mean depth is larger than v2's;
* "below": enough of v1's boundary points are close to v2, face up, and lie under v2's
  nearest point; a "below" pair is no longer a "behind" pair;
* "blocked_by": v1 has no valid grasp and v2 blocks a share `weight` of its blocked grasps.

Other policies (VLM-FIXES-DG) build `Relation`s themselves and reuse the graph step.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from protocol import messages as m
from protocol.errors import ConfigError

RelationKind = Literal["below", "behind", "blocked_by"]


@dataclass(frozen=True)
class RelationConfig:
    """Thresholds of the "behind" and "below" tests."""

    # A pair is "below" only if MORE than this many boundary points of the lower object pass
    # all three tests; paper: "a sufficient number of boundary points (> 50)".
    below_min_points: int = 50
    # Boundary normals must point within this angle of +z [deg]; paper: "within 45° of the
    # positive z axis".
    below_normal_max_deg: float = 45.0
    # Points count as close to the other object within this 3D gap [m]. The paper says only
    # "close proximity"; 2 cm (a few depth pixels at 1 m plus the mask dilation) is torc's choice.
    below_proximity_m: float = 0.02
    # Points count as below when their z is under the other object's nearest point by more
    # than this [m]; paper: "below the closest point on object b" (0).
    below_margin_m: float = 0.0
    # Mean boundary depths must differ by more than this for a "behind" edge [m]; paper: "the
    # object with the larger average depth is labeled as behind" (0: any difference, ties none).
    behind_min_depth_m: float = 0.0

    def __post_init__(self) -> None:
        if self.below_min_points < 0:
            raise ConfigError("below_min_points must be >= 0", got=self.below_min_points)
        if not 0.0 <= self.below_normal_max_deg <= 90.0:
            raise ConfigError(
                "below_normal_max_deg must be in [0, 90]", got=self.below_normal_max_deg
            )
        if not self.below_proximity_m > 0.0:
            raise ConfigError("below_proximity_m must be > 0", got=self.below_proximity_m)
        if not self.below_margin_m >= 0.0 or not self.behind_min_depth_m >= 0.0:
            raise ConfigError(
                "below_margin_m and behind_min_depth_m must be >= 0",
                below_margin_m=self.below_margin_m,
                behind_min_depth_m=self.behind_min_depth_m,
            )


@dataclass(frozen=True)
class Relation:
    """One dependency `v1 -> v2`: object v1 cannot be picked before v2.

    Attributes:
        kind: "below" (v1 below v2), "behind" (v1 behind v2) or "blocked_by" (v1's grasps
            blocked by v2).
        v1: the dependent object.
        v2: the object to remove first.
        weight: "blocked_by": v2's share of v1's blocked grasps; "below" and "behind": 1.0
            (the graph gives them 1 / out-degree).
        points: "below": boundary points of v1 that passed all three tests; else 0.
        depth_gap_m: "below" and "behind": v1's mean boundary depth minus v2's [m]; else NaN.
    """

    kind: RelationKind
    v1: int
    v2: int
    weight: float = 1.0
    points: int = 0
    depth_gap_m: float = math.nan


def below_points(side: m.BoundarySide, config: RelationConfig) -> int:
    """Boundary points of `side` that are close to the other object, face up and lie below it."""
    cos_max = math.cos(math.radians(config.below_normal_max_deg))
    ok = (
        (np.asarray(side.gap_m) <= config.below_proximity_m)
        & (np.asarray(side.normal_z) >= cos_max)
        & (np.asarray(side.dz_m) < -config.below_margin_m)
    )
    return int(np.count_nonzero(ok))


def _depth_ok(side: m.BoundarySide) -> bool:
    return side.pixel_count > 0 and math.isfinite(side.mean_depth_m)


def behind_relation(boundary: m.Boundary, config: RelationConfig) -> Relation | None:
    """The side with the larger mean boundary depth is behind the other; None on a tie.

    A side without valid depth pixels gives no relation.
    """
    a, b = boundary.a, boundary.b
    if not (_depth_ok(a) and _depth_ok(b)):
        return None
    gap = a.mean_depth_m - b.mean_depth_m
    if abs(gap) <= config.behind_min_depth_m:
        return None
    back, front = (a, b) if gap > 0 else (b, a)
    return Relation("behind", back.object_id, front.object_id, depth_gap_m=abs(gap))


def below_relation(boundary: m.Boundary, config: RelationConfig) -> Relation | None:
    """A "below" relation when more than `below_min_points` of a's boundary points pass the tests.

    Both directions are tested. If both pass, the side with more passing points is below;
    on equal counts the deeper side (the one a "behind" test would put at the back) is, and
    with equal depths too the pair gets no "below" relation.
    """
    a, b = boundary.a, boundary.b
    n_a, n_b = below_points(a, config), below_points(b, config)
    a_ok, b_ok = n_a > config.below_min_points, n_b > config.below_min_points
    if not (a_ok or b_ok):
        return None
    if a_ok and b_ok and n_a == n_b:
        a_ok = a.mean_depth_m > b.mean_depth_m
        b_ok = b.mean_depth_m > a.mean_depth_m
        if not (a_ok or b_ok):
            return None
    a_below = a_ok and (not b_ok or n_a > n_b)
    low, high, n = (a, b, n_a) if a_below else (b, a, n_b)
    return Relation(
        "below",
        low.object_id,
        high.object_id,
        points=n,
        depth_gap_m=low.mean_depth_m - high.mean_depth_m,
    )


def surface_relations(
    boundaries: Iterable[m.Boundary], config: RelationConfig | None = None
) -> list[Relation]:
    """One "below" or else one "behind" relation per boundary (none for a tie)."""
    cfg = config or RelationConfig()
    out = []
    for boundary in boundaries:
        relation = below_relation(boundary, cfg) or behind_relation(boundary, cfg)
        if relation is not None:
            out.append(relation)
    return out


def blocked_by_relations(
    blocked_by: Iterable[m.BlockedBy], candidate_ids: Collection[int]
) -> list[Relation]:
    """The "blocked_by" relations of objects without a valid grasp.

    Edges whose blocked object is a candidate (it has a valid grasp), self-edges and edges
    with a weight that is not a positive number are left out.
    """
    return [
        Relation("blocked_by", e.blocked, e.blocker, weight=float(e.weight))
        for e in blocked_by
        if e.blocked not in candidate_ids
        and e.blocked != e.blocker
        and math.isfinite(e.weight)
        and e.weight > 0.0
    ]


def extract_relations(
    request: m.SelectRequest, config: RelationConfig | None = None
) -> list[Relation]:
    """Every heuristic relation of a selection request: boundaries first, then grasps."""
    candidate_ids = {c.object_id for c in request.candidates}
    return [
        *surface_relations(request.boundaries, config),
        *blocked_by_relations(request.blocked_by, candidate_ids),
    ]
