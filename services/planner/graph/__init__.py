"""Dependency graphs between objects for DG-SELECT and the policies that reuse it.

`relations` turns perception's boundaries and the grasp service's blocked grasps into
pairwise relations; `dependency` builds the paper's G(V, E) from any relations and picks the
next object on it; `paths` sums path products over simple paths, exactly or within bounds.
"""

from services.planner.graph.dependency import (
    Decision,
    Edge,
    GraphConfig,
    build_graph,
    describe,
    select,
)
from services.planner.graph.paths import PathBudget, PathSums, simple_path_sums
from services.planner.graph.relations import (
    Relation,
    RelationConfig,
    behind_relation,
    below_relation,
    blocked_by_relations,
    extract_relations,
    surface_relations,
)

__all__ = [
    "Decision",
    "Edge",
    "GraphConfig",
    "PathBudget",
    "PathSums",
    "Relation",
    "RelationConfig",
    "behind_relation",
    "below_relation",
    "blocked_by_relations",
    "build_graph",
    "describe",
    "extract_relations",
    "select",
    "simple_path_sums",
    "surface_relations",
]
