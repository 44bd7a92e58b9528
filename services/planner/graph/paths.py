"""Sums of path products over the simple paths of a weighted digraph from one source.

DG-SELECT scores a sink by the sum, over every simple path from the target node to it, of
the product of the normalised edge weights. Summing over simple paths is #P-hard in
general, but a simple path crosses each strongly connected component (SCC) in one stretch
and the SCCs form a DAG. So:

* between SCCs the sums follow by dynamic programming in topological order, exactly and in
  O(V + E); an acyclic graph is all singleton SCCs and is solved exactly;
* inside a cyclic SCC the simple paths from each entry node are enumerated best-first
  (heaviest prefix first) under a budget of expansions and a floor on prefix mass.

Outgoing weights are normalised to sum to 1, so a path product is the probability that a
random walk takes that path, and the sink mass of all paths that extend a prefix is at most
the prefix's own mass. `unexplored_mass` adds up the mass of every prefix the bounds cut
off: an upper bound on the sink score left uncounted (0 when the sums are exact).
"""

from __future__ import annotations

import heapq
import math
import numbers
from dataclasses import dataclass

import networkx as nx

from protocol.errors import ConfigError, InvalidRequest

Successors = dict[int, list[tuple[int, float]]]


@dataclass(frozen=True)
class PathBudget:
    """Bounds on the simple-path enumeration inside cyclic parts of the graph.

    Neither bound comes from the paper, which enumerates all simple paths; both are torc's
    choice so that one decision on a dense 20-object graph stays well under 100 ms.
    """

    max_expansions: int = 4000  # prefixes expanded, all cyclic SCCs of one call together
    min_path_mass: float = 1e-6  # lighter prefixes are cut off (counted as unexplored)

    def __post_init__(self) -> None:
        if self.max_expansions < 0:
            raise ConfigError("max_expansions must be >= 0", got=self.max_expansions)
        if not 0.0 <= self.min_path_mass < 1.0:
            raise ConfigError("min_path_mass must be in [0, 1)", got=self.min_path_mass)


@dataclass(frozen=True)
class PathSums:
    """Path sums from one source.

    Attributes:
        mass: node -> sum over the simple source->node paths found of their products
            (the source itself 1.0); nodes the source cannot reach are absent.
        best: node -> (product, nodes) of the heaviest simple source->node path found.
        truncated: a bound cut off at least one prefix; `mass` are then lower bounds.
        expansions: prefixes expanded inside cyclic SCCs.
        unexplored_mass: upper bound on the sink mass the bounds left uncounted.
    """

    mass: dict[int, float]
    best: dict[int, tuple[float, tuple[int, ...]]]
    truncated: bool
    expansions: int
    unexplored_mass: float


def normalized_successors(graph: nx.DiGraph, weight: str = "weight") -> Successors:
    """node -> [(successor, weight / sum of its outgoing weights)], heaviest first.

    Self-loops are skipped; weights that are not positive numbers count as 0, and a node
    whose outgoing weights are all 0 splits its mass evenly. Equal weights go in node-id order.
    """
    out: Successors = {}
    for u in graph.nodes:
        succ = [(v, _positive(d.get(weight))) for v, d in graph.succ[u].items() if v != u]
        total = sum(w for _, w in succ)
        if succ and total <= 0.0:
            succ = [(v, 1.0) for v, _ in succ]
            total = float(len(succ))
        out[u] = sorted(((v, w / total) for v, w in succ), key=lambda e: (-e[1], e[0]))
    return out


def _positive(value: object) -> float:
    """`value` as a float when it is a positive finite number, else 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return 0.0
    x = float(value)
    return x if math.isfinite(x) and x > 0.0 else 0.0


class _Bounds:
    """Budget left and mass cut off, shared by the SCCs of one call."""

    def __init__(self, budget: PathBudget) -> None:
        self.left = budget.max_expansions
        self.floor = budget.min_path_mass
        self.expansions = 0
        self.unexplored = 0.0
        self.truncated = False

    def cut(self, mass: float) -> None:
        self.unexplored += mass
        self.truncated = True


Best = dict[int, tuple[float, tuple[int, ...]]]  # node -> (product, path)


def _within_cycles(
    members: set[int],
    mass_in: dict[int, float],
    best_in: Best,
    succ: Successors,
    bounds: _Bounds,
    mass: dict[int, float],
    best: Best,
) -> None:
    """Add the simple paths inside one cyclic SCC to `mass` and `best`, best-first.

    A prefix is one flat record (end node, parent record, entry, product, visited bit mask)
    and the heap holds (-mass, record) pairs: no path tuples per prefix, so allocation and
    the garbage collector stay cheap; paths are rebuilt from parents for the best ones only.
    """
    order = sorted(members)
    bit = {v: 1 << i for i, v in enumerate(order)}
    inner = {u: [(v, bit[v], p) for v, p in succ[u] if v in bit] for u in order}
    records: list[tuple[int, int, int, float, int]] = []  # node, parent, entry, product, mask
    heap: list[tuple[float, int]] = []  # (-mass, record)
    best_at: dict[int, tuple[float, int]] = {}  # node -> (product from the source, record)

    def expand(i: int) -> None:
        u, _, e, q, mask = records[i]
        mass[u] = mass.get(u, 0.0) + mass_in[e] * q
        via = best_in[e][0] * q
        if u not in best_at or via > best_at[u][0]:
            best_at[u] = (via, i)
        base = mass_in[e] * q
        for v, b, p in inner[u]:
            if not mask & b:
                child = base * p
                if child < bounds.floor:
                    bounds.cut(child)
                elif child > 0.0:
                    heapq.heappush(heap, (-child, len(records)))
                    records.append((v, i, e, q * p, mask | b))

    for e in order:  # the entries themselves cost nothing
        if mass_in.get(e, 0.0) > 0.0:
            records.append((e, -1, e, 1.0, bit[e]))
            expand(len(records) - 1)
    while heap and bounds.left > 0:
        bounds.left -= 1
        bounds.expansions += 1
        expand(heapq.heappop(heap)[1])
    if heap:  # neither these prefixes' ends nor anything after them is counted
        bounds.cut(-sum(neg for neg, _ in heap))
    for u, (via, i) in best_at.items():
        inside = []
        while i >= 0:
            inside.append(records[i][0])
            i = records[i][1]
        best[u] = (via, best_in[inside[-1]][1] + tuple(reversed(inside[:-1])))


def simple_path_sums(
    graph: nx.DiGraph, source: int, budget: PathBudget | None = None, weight: str = "weight"
) -> PathSums:
    """Sum and best product over the simple paths from `source` to every node it reaches.

    Args:
        graph: the digraph; edge attribute `weight` is normalised per node first.
        source: the start node (the target).
        budget: bounds on enumeration inside cycles; exact on acyclic graphs regardless.
        weight: name of the edge weight attribute.

    Raises:
        InvalidRequest: `source` is not a node of `graph`.
    """
    if source not in graph:
        raise InvalidRequest(f"source {source!r} is not a graph node", nodes=sorted(graph))
    succ = normalized_successors(graph, weight)
    bounds = _Bounds(budget or PathBudget())
    reach = graph.subgraph(nx.descendants(graph, source) | {source})
    cond = nx.condensation(reach)
    mass_in: dict[int, float] = {source: 1.0}
    best_in: Best = {source: (1.0, (source,))}
    mass: dict[int, float] = {}
    best: Best = {}
    for c in nx.topological_sort(cond):
        members: set[int] = cond.nodes[c]["members"]
        if len(members) == 1:
            (v,) = members
            mass[v] = mass_in.get(v, 0.0)
            best[v] = best_in.get(v, (0.0, (v,)))
        else:
            _within_cycles(members, mass_in, best_in, succ, bounds, mass, best)
        for u in sorted(members):
            if u not in mass:
                continue
            for v, p in succ[u]:
                if v in members:
                    continue
                mass_in[v] = mass_in.get(v, 0.0) + mass[u] * p
                if v not in best_in or best[u][0] * p > best_in[v][0]:
                    best_in[v] = (best[u][0] * p, (*best[u][1], v))
    return PathSums(mass, best, bounds.truncated, bounds.expansions, bounds.unexplored)
