"""Fleet plans: who can serve what, the solver's data with flows, and re-routing.

Before the search, cargo that no AGV could serve alone is set aside with its reason
(DESIGN.md, "Fleet plans"); the rest goes to :func:`service.aco.fleet.solve_fleet`,
with the legs' shortest-path trees and the weights w = t_e * delta * kappa / cap_e when
routes can congest each other. Both live on the contracted graph: a chain's edges are
always driven together, so its traversals are one count and its weight the sum of its
edges' (exact: the induced congestion is linear in w for equal flows). After the
search, :func:`reroute` lets each leg take another path given the other routes' flow.
"""

from __future__ import annotations

import time

import numpy as np

from service.aco.routes import FleetData, make_data
from service.domain import cost as cm
from service.domain.contraction import cheapest_super_arcs, leg_super_arcs
from service.domain.problem import Problem
from service.domain.schemas import PlanRequest, Unassigned
from service.planning.report import PlannedRoute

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
        g, c, paths = problem.graph, problem.contracted, problem.paths
        assert g is not None and c is not None and paths is not None
        arrived = paths.pred >= 0
        into = np.where(arrived, paths.pred, 0)
        flows = (np.where(arrived, c.tail[into], -1).astype(np.int32), np.where(arrived, c.chain[into], -1).astype(np.int32),
                 np.arange(p, dtype=np.int32), paths.nodes.astype(np.int32), c.per_chain(g, w))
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
    congestion, and the congestion it adds to the others. That is a shortest path (on the
    contracted graph, per chain), so a leg never gets worse (nor makes its route longer
    than ``max_distance``); legs are revisited until none changes, at most ``rounds``
    times and until ``deadline`` (``time.perf_counter()``).
    """
    w = interaction_weights(problem, request)
    g, c, paths = problem.graph, problem.contracted, problem.paths
    if w is None or g is None or c is None or paths is None:
        return routes
    gamma = request.cost_model.gamma
    w_chain = c.per_chain(g, w)
    legs = [[leg_super_arcs(c, paths, i, j) for i, j in zip(r.places[:-1], r.places[1:])] if r.stops else []
            for r in routes]
    flow = np.array([np.bincount(c.chain[np.concatenate(ls)], minlength=c.n_chains) if ls else
                     np.zeros(c.n_chains, np.int64) for ls in legs])
    total = flow.sum(axis=0)
    length = [float(sum(c.length[leg].sum() for leg in ls)) for ls in legs]
    changed_any = False
    for _ in range(rounds):
        changed = False
        for r, route in enumerate(routes):
            for k, (i, j) in enumerate(zip(route.places[:-1], route.places[1:])) if route.stops else ():
                if time.perf_counter() > deadline:
                    return _with_arcs(routes, legs, c) if changed_any else routes
                old = legs[r][k]
                others = (total - flow[r])[c.chain]  # unchanged by r's own legs
                special = (_special(problem, i) + _special(problem, j)) / 2
                weight = c.length / (gamma * special) + c.congestion + 2 * w_chain[c.chain] * others
                new = cheapest_super_arcs(c, weight, int(paths.nodes[i]), int(paths.nodes[j]),
                                          limit=float(weight[old].sum()) - _EPS)
                if new is None or len(new) == 0:
                    continue
                longer = float(c.length[new].sum() - c.length[old].sum())
                if length[r] + longer > max_distance[r] + _EPS:
                    continue
                np.subtract.at(flow[r], c.chain[old], 1)
                np.add.at(flow[r], c.chain[new], 1)
                np.subtract.at(total, c.chain[old], 1)
                np.add.at(total, c.chain[new], 1)
                legs[r][k], changed, changed_any = new, True, True
                length[r] += longer
        if not changed:
            break
    return _with_arcs(routes, legs, c) if changed_any else routes


def _with_arcs(routes: list[PlannedRoute], legs: list[list[np.ndarray]], c) -> list[PlannedRoute]:
    return [PlannedRoute(r.agv, r.places, [c.expand(leg) for leg in legs[k]] if r.stops else None)
            for k, r in enumerate(routes)]


def _special(problem: Problem, place: int) -> float:
    return float(problem.cargo_tensor[place, 5]) if 0 < place < problem.n else cm.DEPOT_SPECIAL
