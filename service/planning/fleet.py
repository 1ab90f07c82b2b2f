"""Fleet plans: who can serve what, the solver's data with flows, and re-routing.

Before the search, cargo that no AGV could serve alone is set aside with its reason
(DESIGN.md, "Fleet plans"); the rest goes to :func:`service.aco.fleet.solve_fleet`,
with the legs' shortest-path trees and per-edge weights w_e = t_e * delta * kappa /
cap_e when routes can congest each other. After it, :func:`reroute` lets each leg take
another path through the graph given the other routes' flow.
"""

from __future__ import annotations

import time

import numpy as np

from service.aco.routes import FleetData, make_data
from service.domain import cost as cm
from service.domain.graph import cheapest_path, tree_edges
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


def reroute(
    problem: Problem,
    request: PlanRequest,
    routes: list[PlannedRoute],
    max_distance: list[float],
    deadline: float = np.inf,
    rounds: int = 3,
) -> list[PlannedRoute]:
    """Give each leg its cheapest path through the graph given the other routes' flow.

    With the others' flow O fixed, a leg's share of the plan cost along a path is the sum
    over its edges of l_e / (gamma * sc_ij) + con_e + 2 * w_e * O_e: its own handling and
    congestion, and the congestion it adds to the others. That is a shortest path, so a
    leg never gets worse (nor makes its route longer than ``max_distance``); legs are
    revisited until none changes, at most ``rounds`` times and until ``deadline``
    (``time.perf_counter()``).
    """
    w = interaction_weights(problem, request)
    g = problem.graph
    if w is None or g is None:
        return routes
    gamma = request.cost_model.gamma
    static = g.congestion(slice(None), g.edge_traffic)
    paths = [list(leg_paths(problem, r) or []) if r.stops else [] for r in routes]
    arcs = [[_arcs(g, nodes) for nodes in legs] for legs in paths]
    n_edges = len(g.edge_length)
    flow = np.array([np.bincount(g.arc_edge[np.concatenate(legs)], minlength=n_edges) if legs else
                     np.zeros(n_edges, np.int64) for legs in arcs])
    total = flow.sum(axis=0)
    length = [float(sum(g.edge_length[g.arc_edge[leg]].sum() for leg in legs)) for legs in arcs]
    for _ in range(rounds):
        changed = False
        for r, route in enumerate(routes):
            for k, (i, j) in enumerate(zip(route.places[:-1], route.places[1:])) if route.stops else ():
                if time.perf_counter() > deadline:
                    return _with_paths(routes, paths)
                old = arcs[r][k]
                others = total - flow[r]  # unchanged by r's own legs
                special = (_special(problem, i) + _special(problem, j)) / 2
                arc_w = (g.edge_length / (gamma * special) + static + 2 * w * others)[g.arc_edge]
                new_nodes = cheapest_path(g, arc_w, int(problem.stop_nodes[i]), int(problem.stop_nodes[j]),
                                          limit=float(arc_w[old].sum()) - _EPS)
                if new_nodes is None:
                    continue
                new = _arcs(g, new_nodes)
                longer = float(g.edge_length[g.arc_edge[new]].sum() - g.edge_length[g.arc_edge[old]].sum())
                if length[r] + longer > max_distance[r] + _EPS:
                    continue
                np.subtract.at(flow[r], g.arc_edge[old], 1)
                np.add.at(flow[r], g.arc_edge[new], 1)
                np.subtract.at(total, g.arc_edge[old], 1)
                np.add.at(total, g.arc_edge[new], 1)
                arcs[r][k], paths[r][k], changed = np.asarray(new), new_nodes, True
                length[r] += longer
        if not changed:
            break
    return _with_paths(routes, paths)


def _with_paths(routes: list[PlannedRoute], paths: list[list[list[int]]]) -> list[PlannedRoute]:
    return [PlannedRoute(r.agv, r.places, paths[k] if r.stops else None) for k, r in enumerate(routes)]


def _special(problem: Problem, place: int) -> float:
    return float(problem.cargo_tensor[place, 5]) if 0 < place < problem.n else cm.DEPOT_SPECIAL


def _arcs(g, nodes: list[int]) -> np.ndarray:
    return np.array([g.arc(u, v) for u, v in zip(nodes[:-1], nodes[1:])], dtype=np.int64)
