"""Routes -> response: legs, node paths, per-edge figures and totals.

Every figure is computed here from the problem's arrays and the plan's own paths by the
cost model of DESIGN.md, the congestion between routes included, never copied from the
solver: what the solver optimised and what the client reads can be checked against each
other (tests/recompute.py does so independently from the request).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from service.domain import cost as cm
from service.domain.problem import DEPOT, Problem
from service.planning.clock import timeline
from service.domain.schemas import (
    Cargo,
    Leg,
    Load,
    NodeId,
    PlanRequest,
    Route,
    Totals,
    Unassigned,
)


@dataclass(frozen=True)
class PlannedRoute:
    """One AGV's route as places: its start, the cargo in visiting order, its end.

    ``arcs`` gives each leg's arcs of the warehouse graph where the plan chose them
    (re-routing around the other routes' flow); None means every leg follows its
    shortest path.
    """

    agv: NodeId
    places: list[int]
    arcs: list[np.ndarray] | None = None
    carried: tuple[int, ...] = ()  # cargo places on board from the start
    on_edge: bool = False  # it starts on an edge it must finish

    @property
    def stops(self) -> list[int]:
        return self.places[1:-1]

    @property
    def moves(self) -> bool:
        """Whether the AGV drives: it has stops, cargo on board to bring to its end, or an
        edge to finish."""
        return bool(self.stops) or bool(self.carried) or self.on_edge


def leg_arcs(problem: Problem, route: PlannedRoute) -> list[np.ndarray] | None:
    """Warehouse-graph arcs of each leg of the route (None without a graph)."""
    if problem.graph is None:
        return None
    if route.arcs is not None:
        return route.arcs
    return [problem.leg_arcs(i, j) for i, j in zip(route.places[:-1], route.places[1:])]


def report(
    problem: Problem, request: PlanRequest, routes: list[PlannedRoute], unassigned: list[Unassigned]
) -> tuple[list[Route], Totals]:
    """The response's routes (those that move) and totals."""
    moving = [r for r in routes if r.moves]
    g = problem.graph
    kappa = request.cost_model.agv_traffic
    arcs: list[list[np.ndarray]] = []  # per route, per leg: arc indices
    own: list[np.ndarray] = []  # per route: traversals per request edge
    for r in moving:
        legs = leg_arcs(problem, r) or []
        arcs.append(legs)
        if g is not None:
            used = g.arc_edge[np.concatenate(legs)] if legs else np.zeros(0, np.int64)
            own.append(np.bincount(used, minlength=len(g.edge_length)))
    total = np.sum(own, axis=0) if own else None

    out: list[Route] = []
    for q, r in enumerate(moving):
        if g is None:
            legs = [_metric_leg(problem, r, k, i, j) for k, (i, j) in enumerate(pairwise(r.places))]
        else:
            legs = _graph_legs(problem, request, r, arcs[q], own[q], total, kappa)
        cargo = [request.cargo[p - 1] for p in (*r.carried, *r.stops) if not problem.is_drop(p)]
        out.append(Route(
            agv=r.agv,
            stops=[problem.stop_ids[problem.cargo_at(p)] for p in r.stops],
            on_board=[problem.stop_ids[p] for p in r.carried] if r.carried else None,
            legs=legs,
            load=Load(weight=sum(c.weight for c in cargo), size=sum(c.size for c in cargo), items=len(cargo)),
            distance=float(sum(leg.distance for leg in legs)),
            congestion=float(sum(leg.congestion for leg in legs)),
            induced_congestion=float(sum(leg.induced_congestion for leg in legs)),
            cost=float(sum(leg.cost for leg in legs)),
        ))
    clock = request.has_clock
    if clock:
        cargo_of: dict[NodeId, Cargo] = {c.id: c for c in request.cargo}
        out = [timeline(route, request, cargo_of) for route in out]
        lateness = request.cost_model.lateness
        if lateness > 0:  # soft windows: a late start costs, in the route's cost
            late = [lateness * sum(cargo_of[v.cargo].priority * v.late for v in r.visits) for r in out]
            out = [r.model_copy(update={"late_cost": lc, "cost": r.cost + lc}) for r, lc in zip(out, late)]
    utilisation = None
    if g is not None and total is not None and total.any():
        used = np.flatnonzero(total)
        load = cm.met_traffic(g.edge_traffic[used], total[used], kappa) / g.edge_capacity[used]
        utilisation = float(load.max())
    totals = Totals(
        distance=float(sum(r.distance for r in out)),
        congestion=float(sum(r.congestion for r in out)),
        induced_congestion=float(sum(r.induced_congestion for r in out)),
        cost=float(sum(r.cost for r in out)),
        max_utilisation=utilisation,
        agvs_used=len(out),
    )
    if clock:
        visits = [v for r in out for v in r.visits]
        totals = totals.model_copy(update={"makespan": max((r.end_time for r in out), default=0.0),
                                           "wait": float(sum(v.wait for v in visits)),
                                           "lateness": float(sum(v.late for v in visits)),
                                           **({"late_cost": float(sum(r.late_cost for r in out))}
                                              if request.cost_model.lateness > 0 else {})})
    return out, totals


def _name(problem: Problem, route: PlannedRoute, place: int, end: bool) -> NodeId:
    """Leg ends: cargo ids, 'depot', or the AGV's own 'start' / 'end' elsewhere."""
    if place == 0:
        return DEPOT
    if problem.cargo_at(place) > 0:  # a cargo's pick or its drop
        return problem.stop_ids[problem.cargo_at(place)]
    return "end" if end else "start"


def place_attributes(problem: Problem, place: int) -> tuple[float, float, float]:
    """(size, weight, special) of a place; terminals count as the depot does (Eq. 7), a
    transport order's drop as its cargo."""
    size, weight, special = problem.attributes[place]
    return float(size), float(weight), float(special)


_EDGE_FIELDS = ("source", "target", "edge", "length", "free_flow_time", "traffic", "congestion")


def _metric_leg(problem: Problem, route: PlannedRoute, k: int, i: int, j: int) -> Leg:
    last = k == len(route.places) - 2
    con = float(problem.congestion[i, j])
    return Leg(from_=_name(problem, route, i, False), to=_name(problem, route, j, last), path=None, edges=None,
               distance=float(problem.distance[i, j]), handling=float(problem.cost[i, j]) - con, congestion=con,
               induced_congestion=0.0, cost=float(problem.cost[i, j]))


def _graph_legs(problem: Problem, request: PlanRequest, route: PlannedRoute, legs: list[np.ndarray],
                own: np.ndarray, total: np.ndarray, kappa: float) -> list[Leg]:
    """The route's legs over the warehouse graph. The figures of all its edges are computed
    at once, then cut into legs: per-leg numpy calls were most of a 500-stop report."""
    g, c = problem.graph, request.cost_model
    ids = g.ids
    bounds = np.cumsum([0, *map(len, legs)]).tolist()
    arcs = np.concatenate(legs) if legs else np.zeros(0, np.int64)
    e = g.arc_edge[arcs]
    others = total[e] - own[e]  # an AGV does not congest itself
    traffic = cm.met_traffic(g.edge_traffic[e], others, kappa)
    con = g.congestion(e, traffic)
    extra = g.congestion(e, kappa * others)
    length = g.edge_length[e]
    tails, heads = g.arc_src[arcs].tolist(), g.weight.indices[arcs].tolist()
    virtual = problem.virtual_edges or {}  # an AGV's position: the rest of the request edge it is on
    columns = ([virtual.get(x, x) for x in e.tolist()], length.tolist(), g.edge_time[e].tolist(), traffic.tolist(),
               con.tolist())
    out = []
    places = route.places
    for k, (i, j) in enumerate(pairwise(places)):
        s, t = bounds[k], bounds[k + 1]
        path = [ids[v] for v in ([tails[s], *heads[s:t]] if t > s else [int(problem.stop_nodes[i])])]
        # One validation of the leg from plain lists and dicts, in pydantic-core: about 1.2 us
        # an edge, against 3.8 for LegEdge.model_construct (which runs in Python).
        edges = [dict(zip(_EDGE_FIELDS, row))
                 for row in zip(path[:-1], path[1:], *(col[s:t] for col in columns))]
        distance, congestion, induced = float(length[s:t].sum()), float(con[s:t].sum()), float(extra[s:t].sum())
        (s1, w1, c1), (s2, w2, c2) = place_attributes(problem, i), place_attributes(problem, j)
        hand = float(cm.pair_handling(distance, (s1 + s2) / 2, (w1 + w2) / 2, (c1 + c2) / 2, c.alpha, c.beta, c.gamma))
        out.append(Leg.model_validate({
            "from": _name(problem, route, i, False), "to": _name(problem, route, j, k == len(places) - 2),
            "path": path, "edges": edges, "distance": distance, "handling": hand, "congestion": congestion,
            "induced_congestion": induced, "cost": hand + congestion,
        }))
    return out
