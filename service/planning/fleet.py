"""Fleet plans: who can serve what, the solver's data with flows, and re-routing.

Before the search, cargo that no AGV could serve alone is set aside with its reason
(DESIGN.md, "Fleet plans"); the rest goes to :func:`service.aco.fleet.solve_fleet`,
with the legs' shortest-path trees and per-edge weights w_e = t_e * delta * kappa /
cap_e when routes can congest each other. After it, :func:`reroute` lets each leg take
another path through the graph given the other routes' flow.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from scipy.sparse.csgraph import dijkstra

from service.aco.routes import FleetData, make_data
from service.domain import cost as cm
from service.domain.graph import tree_edges
from service.domain.problem import Problem
from service.domain.schemas import PlanRequest, Unassigned
from service.planning.report import PlannedRoute, leg_paths

_EPS = 1e-9


def interaction_weights(problem: Problem, request: PlanRequest) -> np.ndarray | None:
    """w_e = t_e * delta * kappa / cap_e per request edge, or None when routes cannot
    congest each other (no graph, kappa = 0 or delta = 0)."""
    g = problem.graph
    kappa = request.cost_model.agv_traffic
    if g is None or kappa <= 0 or g.delta <= 0:
        return None
    w = cm.edge_congestion(g.edge_time, kappa, g.edge_capacity, g.delta)
    return w if w.max() > 0 else None


def fleet_data(problem: Problem, request: PlanRequest) -> tuple[FleetData, list[Unassigned]]:
    """The solver's problem over all places, and the cargo no AGV can serve on its own."""
    assert request.agvs is not None and problem.agv_start is not None and problem.agv_end is not None
    agvs, n, p = request.agvs, problem.n, problem.n_places
    cap = np.array([[np.inf if v is None else v for v in (a.capacity.weight, a.capacity.size, a.capacity.items)]
                    for a in agvs], dtype=np.float64)
    max_distance = np.array([np.inf if a.max_distance is None else a.max_distance for a in agvs])
    demand = np.zeros((p, 3))
    demand[1:n, 0] = [c.weight for c in request.cargo]
    demand[1:n, 1] = [c.size for c in request.cargo]
    demand[1:n, 2] = 1.0

    start, end = problem.agv_start, problem.agv_end
    fits = (demand[None, 1:n, :] <= cap[:, None, :] + _EPS).all(axis=2)  # (K, cargo)
    out, back = problem.distance[start][:, 1:n], problem.distance[1:n][:, end].T
    reach = np.isfinite(out) & np.isfinite(back)
    within = out + back <= max_distance[:, None] + _EPS
    unassigned: list[Unassigned] = []
    plannable = np.zeros(n - 1, dtype=bool)
    for k, c in enumerate(request.cargo):
        if not fits[:, k].any():
            reason, why = "exceeds_capacity", "heavier or larger than any AGV carries"
        elif not (fits[:, k] & reach[:, k]).any():
            reason, why = "unreachable", "no AGV that can carry it can reach it and get to its end"
        elif not (fits[:, k] & reach[:, k] & within[:, k]).any():
            reason, why = "max_distance", "every AGV that can carry it would drive beyond its max_distance"
        else:
            plannable[k] = True
            continue
        unassigned.append(Unassigned(id=c.id, reason=reason, message=f"cargo {c.id!r}: {why}"))
    priority = np.zeros(p)
    priority[1:n] = np.where(plannable, [c.priority for c in request.cargo], 0.0)

    flows = None
    w = interaction_weights(problem, request)
    if w is not None:
        g, paths = problem.graph, problem.paths
        assert g is not None and paths is not None and problem.stop_nodes is not None
        flows = (paths.predecessors.astype(np.int32), tree_edges(g, paths),
                 np.arange(p, dtype=np.int32), problem.stop_nodes.astype(np.int32), w)
    data = make_data(problem.cost, problem.distance, demand, priority, start.astype(np.int32),
                     end.astype(np.int32), cap, max_distance, flows)
    return data, unassigned


def plan_cost(problem: Problem, request: PlanRequest, routes: list[PlannedRoute]) -> float:
    """The plan's cost (Eq. 9 with the congestion between routes), from its paths."""
    from service.planning.report import report

    _, totals = report(problem, request, routes, [])
    return totals.cost


def reroute(
    problem: Problem, request: PlanRequest, routes: list[PlannedRoute], max_distance: list[float], rounds: int = 3
) -> list[PlannedRoute]:
    """Give each leg its cheapest path through the graph given the other routes' flow.

    With the others' flow O fixed, a leg's share of the plan cost along a path is the sum
    over its edges of l_e / (gamma * sc_ij) + con_e + 2 * w_e * O_e: its own handling and
    congestion, and the congestion it adds to the others. That is a shortest path, so a
    leg never gets worse (nor makes its route longer than ``max_distance``); legs are
    revisited until none changes (at most ``rounds``).
    """
    w = interaction_weights(problem, request)
    g = problem.graph
    if w is None or g is None:
        return routes
    cm_ = request.cost_model
    paths = [list(leg_paths(problem, r) or []) if r.stops else [] for r in routes]
    arcs = [[_arcs(g, nodes) for nodes in legs] for legs in paths]
    flow = [Counter(int(g.arc_edge[a]) for leg in legs for a in leg) for legs in arcs]
    total = sum(flow, Counter())
    length = [sum(float(g.edge_length[g.arc_edge[a]]) for leg in legs for a in leg) for legs in arcs]
    for _ in range(rounds):
        changed = False
        for r, route in enumerate(routes):
            if not route.stops:
                continue
            for k, (i, j) in enumerate(zip(route.places[:-1], route.places[1:])):
                old = arcs[r][k]
                for a in old:
                    e = int(g.arc_edge[a])
                    flow[r][e] -= 1
                    total[e] -= 1
                others = np.zeros(len(w))
                for e, f in total.items():
                    others[e] += f
                for e, f in flow[r].items():
                    others[e] -= f
                special = (_special(problem, i) + _special(problem, j)) / 2
                edge_w = g.edge_length / (cm_.gamma * special) + g.congestion(slice(None), g.edge_traffic) + 2 * w * others
                arc_w = edge_w[g.arc_edge]
                new_nodes = _cheapest(g, arc_w, int(problem.stop_nodes[i]), int(problem.stop_nodes[j]))
                new = _arcs(g, new_nodes) if new_nodes is not None else old
                longer = g.edge_length[g.arc_edge[new]].sum() - g.edge_length[g.arc_edge[old]].sum()
                if (new_nodes is not None and arc_w[new].sum() < arc_w[old].sum() - _EPS
                        and length[r] + longer <= max_distance[r] + _EPS):
                    arcs[r][k], paths[r][k], changed = new, new_nodes, True
                    length[r] += longer
                for a in arcs[r][k]:
                    e = int(g.arc_edge[a])
                    flow[r][e] += 1
                    total[e] += 1
        if not changed:
            break
    return [PlannedRoute(r.agv, r.places, paths[k] if r.stops else None) for k, r in enumerate(routes)]


def _special(problem: Problem, place: int) -> float:
    return float(problem.cargo_tensor[place, 5]) if 0 < place < problem.n else cm.DEPOT_SPECIAL


def _arcs(g, nodes: list[int]) -> list[int]:
    return [g.arc(u, v) for u, v in zip(nodes[:-1], nodes[1:])]


def _cheapest(g, arc_w: np.ndarray, source: int, target: int) -> list[int] | None:
    import scipy.sparse as sp

    m = sp.csr_matrix((arc_w, g.weight.indices, g.weight.indptr), shape=g.weight.shape)
    _, pred = dijkstra(m, directed=True, indices=source, return_predecessors=True)
    if target != source and pred[target] < 0:
        return None
    out = [target]
    while out[-1] != source:
        out.append(int(pred[out[-1]]))
    return out[::-1]
