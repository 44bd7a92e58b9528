"""Behind, below and blocked-by relations from hand-built boundaries and blocked grasps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol import messages as m
from protocol.errors import ConfigError
from services.planner.graph.relations import (
    RelationConfig,
    behind_relation,
    below_points,
    below_relation,
    blocked_by_relations,
    surface_relations,
)

CFG = RelationConfig()


def side(oid, depth, n=0, up=0, normal_deg=0.0, gap=0.01, dz=-0.01):
    """A boundary side of `n` points whose first `up` points pass the below tests (if the
    other arguments let them) and whose other points face sideways."""
    normal_z = np.zeros(n, np.float32)
    normal_z[:up] = math.cos(math.radians(normal_deg))
    return m.BoundarySide(
        object_id=oid,
        pixel_count=n,
        mean_depth_m=depth,
        normal_z=normal_z,
        gap_m=np.full(n, gap, np.float32),
        dz_m=np.full(n, dz, np.float32),
    )


def test_the_deeper_side_is_behind():
    """Object 2 at a larger mean boundary depth is behind object 1: edge 2 -> 1."""
    r = behind_relation(m.Boundary(a=side(1, 1.10, 5), b=side(2, 1.15, 5)), CFG)
    assert r is not None
    assert (r.kind, r.v1, r.v2) == ("behind", 2, 1)
    assert r.depth_gap_m == pytest.approx(0.05)
    r = behind_relation(m.Boundary(a=side(1, 1.20, 5), b=side(2, 1.15, 5)), CFG)
    assert r is not None and (r.v1, r.v2) == (1, 2)


def test_equal_depths_or_missing_depths_give_no_behind_edge():
    """Equal mean depths, or a side without depth pixels, give no behind relation."""
    assert behind_relation(m.Boundary(a=side(1, 1.1, 5), b=side(2, 1.1, 5)), CFG) is None
    assert behind_relation(m.Boundary(a=side(1, 0.0, 0), b=side(2, 1.1, 5)), CFG) is None


def test_fifty_points_are_not_enough_but_fifty_one_are():
    """The paper's "> 50": 50 qualifying points give no below relation, 51 do."""
    assert below_relation(m.Boundary(a=side(1, 1.2, 80, up=50), b=side(2, 1.1, 80)), CFG) is None
    r = below_relation(m.Boundary(a=side(1, 1.2, 80, up=51), b=side(2, 1.1, 80)), CFG)
    assert r is not None
    assert (r.kind, r.v1, r.v2, r.points) == ("below", 1, 2, 51)


def test_normals_beyond_45_deg_do_not_count():
    """Points whose normals are 50 deg off +z do not count; at 40 deg they do."""
    assert below_points(side(1, 1.2, 60, up=60, normal_deg=50.0), CFG) == 0
    assert below_points(side(1, 1.2, 60, up=60, normal_deg=40.0), CFG) == 60


def test_far_points_and_points_above_do_not_count():
    """Points 3 cm from the other object (> 2 cm) or above its nearest point do not count."""
    assert below_points(side(1, 1.2, 60, up=60, gap=0.03), CFG) == 0
    assert below_points(side(1, 1.2, 60, up=60, gap=0.02), CFG) == 60
    assert below_points(side(1, 1.2, 60, up=60, dz=0.01), CFG) == 0
    assert below_points(side(1, 1.2, 60, up=60, dz=0.0), CFG) == 0


def test_below_wins_over_behind():
    """A pair that passes the below test gives one below relation and no behind relation."""
    boundary = m.Boundary(a=side(1, 1.10, 80), b=side(2, 1.15, 80, up=70))
    assert behind_relation(boundary, CFG) is not None
    (r,) = surface_relations([boundary], CFG)
    assert (r.kind, r.v1, r.v2, r.points) == ("below", 2, 1, 70)


def test_when_both_sides_pass_the_one_with_more_points_is_below():
    """Both sides pass: 60 points on 1 against 55 on 2 make 1 below 2, and the reverse."""
    r = below_relation(m.Boundary(a=side(1, 1.1, 80, up=60), b=side(2, 1.2, 80, up=55)), CFG)
    assert r is not None and (r.v1, r.v2) == (1, 2)
    r = below_relation(m.Boundary(a=side(1, 1.1, 80, up=55), b=side(2, 1.2, 80, up=60)), CFG)
    assert r is not None and (r.v1, r.v2) == (2, 1)


def test_equal_counts_go_to_the_deeper_side_and_equal_depths_to_none():
    """Equal passing counts: the deeper side is below; equal depths too give no relation."""
    r = below_relation(m.Boundary(a=side(1, 1.1, 80, up=60), b=side(2, 1.2, 80, up=60)), CFG)
    assert r is not None and (r.v1, r.v2) == (2, 1)
    assert (
        below_relation(m.Boundary(a=side(1, 1.1, 80, up=60), b=side(2, 1.1, 80, up=60)), CFG)
        is None
    )


def test_blocked_by_keeps_only_objects_without_a_valid_grasp():
    """Edges of candidates, self-edges and non-positive weights are dropped; weights kept."""
    edges = [
        m.BlockedBy(blocked=3, blocker=4, weight=0.75),
        m.BlockedBy(blocked=5, blocker=4, weight=1.0),  # 5 is a candidate
        m.BlockedBy(blocked=3, blocker=3, weight=1.0),
        m.BlockedBy(blocked=3, blocker=6, weight=0.0),
        m.BlockedBy(blocked=3, blocker=7, weight=float("nan")),
    ]
    (r,) = blocked_by_relations(edges, candidate_ids={5})
    assert (r.kind, r.v1, r.v2, r.weight) == ("blocked_by", 3, 4, 0.75)


def test_config_rejects_out_of_range_thresholds():
    """Negative counts, angles past 90 deg and a zero proximity are ConfigErrors."""
    for bad in ({"below_min_points": -1}, {"below_normal_max_deg": 95.0},
                {"below_proximity_m": 0.0}, {"below_margin_m": float("nan")}):  # fmt: skip
        with pytest.raises(ConfigError):
            RelationConfig(**bad)
