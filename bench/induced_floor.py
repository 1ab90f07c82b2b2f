"""A lower bound on the congestion between routes that any feasible plan of a fleet pays.

The bench reports a plan's induced congestion (the kappa term of Eq. 10, DESIGN.md) as a
ratio to PyVRP's blind plan's. Whether a ratio is good depends on how much of it no plan
can avoid, so the bench prints this bound beside it.

The argument. Route r traverses edge e f_re times and the plan F_e = sum_r f_re times; the
induced congestion is sum_e w_e (F_e^2 - sum_r f_re^2) = sum_e w_e sum_{r != s} f_re f_se,
with w_e = t_e delta kappa / cap_e. Every term is >= 0 and grows with every f, so
traversals a plan adds never lower it. Take a cut: edges whose removal parts the depot
from some cargo. A closed route from the depot that serves cargo beyond the cut crosses it
at least twice, and the routes that serve that cargo must carry its demand: at least R of
them, the fewest AGVs whose capacities sum to it in every dimension. Dropping a route's
crossings beyond two lowers no term, and then f_re is 0, 1 or 2, so sum_r f_re^2 <= min(2 F_e,
F_e^2): the cut's edges pay at least sum_e w_e max(F_e^2 - 2 F_e, 0) over integers F_e >= 0
summing to 2R. That is a separable convex minimum (taken greedily) that grows with R, so
more routes than R cannot go below it. Cuts with no edge in common add up.

The cuts used, in this order, each where it shares no edge with the cuts before it: the
depot's own edges (every cargo off the depot lies beyond them); for each level, the edges
between the levels at or below it and those above (lifts, in a warehouse); and rings around
the depot, the edges from the nodes r hops from it to those r + 1 hops away (the front cross
aisle, where every route starts). Rings that take a lift edge are left out, so the lifts
count by level, which bounds them tighter (rings first: 0.24 of the blind plan's induced
congestion on the families, against 0.55 in this order). Rings further out have an edge for
every route that must cross and bound nothing, so the bound is below the true least
congestion. It holds where every AGV starts and ends at the depot with nothing on board and
every cargo is brought to the depot, as in the families.
"""

from __future__ import annotations

import heapq

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from service.domain.problem import Problem
from service.domain.schemas import PlanRequest
from service.planning.fleet import interaction_weights


def routes_needed(request: PlanRequest, cargo: list[int]) -> int:
    """The fewest AGVs whose capacities hold ``cargo`` (indices of request.cargo), each
    capacity dimension apart: a lower bound on the routes that serve it."""
    if not cargo:
        return 0
    need = 0
    for dim in ("weight", "size", "items"):
        caps = sorted((c for a in request.agvs if (c := getattr(a.capacity, dim)) is not None), reverse=True)
        if not caps:
            continue
        demand = len(cargo) if dim == "items" else sum(getattr(request.cargo[k], dim) for k in cargo)
        held, routes = 0.0, 0
        while held < demand - 1e-9 and routes < len(caps):
            held += caps[routes]
            routes += 1
        need = max(need, routes)
    return need


def cut_floor(weights: np.ndarray, routes: int) -> float:
    """min sum_e w_e max(F_e^2 - 2 F_e, 0) over integers F_e >= 0 with sum F_e = 2 routes: one
    traversal at a time onto the edge where it adds least (nothing for an edge's first two,
    w_e (2 F_e - 1) after)."""
    flows = [0] * len(weights)
    heap = [(0.0, e) for e in range(len(weights))]
    heapq.heapify(heap)
    total = 0.0
    for _ in range(2 * routes if len(weights) else 0):
        add, e = heapq.heappop(heap)
        total += add
        flows[e] += 1
        heapq.heappush(heap, (0.0 if flows[e] < 2 else float(weights[e]) * (2 * flows[e] - 1), e))
    return total


def _hops(n: int, ends: np.ndarray, source: int) -> np.ndarray:
    """Edges from ``source`` to every node, either direction of an edge (unreached: n)."""
    graph = csr_matrix((np.ones(len(ends)), (ends[:, 0], ends[:, 1])), shape=(n, n))
    hops = shortest_path(graph, directed=False, unweighted=True, indices=source)
    return np.where(np.isfinite(hops), hops, n).astype(np.int64)


def induced_floor(problem: Problem, request: PlanRequest) -> dict[str, float]:
    """The bound by cut ("depot", "levels above z=0", ...); its sum bounds the plan's induced
    congestion. A cut that shares an edge with one before it (a lift from the depot itself, an
    edge that spans two levels' boundaries) is left out: its edge would count twice."""
    g = problem.graph
    if g is None or len(g.edge_length) != len(request.warehouse.edges):
        raise ValueError("the floor reads the request's own edges: a graph without contraction")
    if any(a.start not in (None, request.depot) or a.end not in (None, request.depot) or a.position is not None
           or a.on_board for a in request.agvs) or any(c.deliver_to is not None for c in request.cargo):
        # An AGV elsewhere need not cross the depot's cut, and one carrying transport orders may
        # cross a cut again and again with the same capacity.
        raise ValueError("the floor holds where every AGV starts and ends at the depot, empty, and every cargo "
                         "is a pick for the depot")
    ends = np.array([(g.index[e.source], g.index[e.target]) for e in request.warehouse.edges])
    w = interaction_weights(problem, request)
    if w is None:  # routes that cannot congest each other
        w = np.zeros(len(ends))
    depot = g.index[request.depot]
    node = np.array([g.index[c.node] for c in request.cargo])
    cuts = {"depot": ((ends[:, 0] == depot) | (ends[:, 1] == depot), node != depot)}
    z = g.xyz[:, 2]
    for h in np.unique(z)[:-1]:
        below = z <= h
        name = f"levels above z={h:g}" if below[depot] else f"levels at or below z={h:g}"
        cuts[name] = (below[ends[:, 0]] != below[ends[:, 1]], below[node] != below[depot])
    hops = _hops(len(g.xyz), ends, depot)
    for r in range(1, int(hops.max())):
        inside = hops <= r
        cuts[f"ring {r}"] = (inside[ends[:, 0]] != inside[ends[:, 1]], ~inside[node])
    used = np.zeros(len(ends), bool)
    out = {}
    for name, (edges, beyond) in cuts.items():
        if (used & edges).any():
            continue
        used |= edges
        out[name] = cut_floor(w[edges], routes_needed(request, np.flatnonzero(beyond).tolist()))
    return {k: v for k, v in out.items() if v > 0 or not k.startswith("ring")}  # a ring with an edge per route bounds nothing
