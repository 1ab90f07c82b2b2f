"""Fleet plans: who can serve what, the solver's data, congestion priced into the legs,
and re-routing.

Before the search, cargo that no AGV could serve alone is set aside with its reason
(DESIGN.md, "Fleet plans"); the rest goes to :func:`service.aco.fleet.solve_fleet`.

Routes congest each other through the edges they share, and every leg may leave its
shortest path to avoid the others (:func:`reroute_legs`: each leg in turn takes its
cheapest path given the other routes' flow, a best response). Pricing a plan with every
leg fixed on its shortest path overstates what a crowded lift will cost once its legs
re-route, and a search on that price trades static cost for congestion that re-routing
removes for free (bench/RESULTS.md). So the search prices the congestion linearly
instead (:class:`CongestionPrices`): each traversal of chain e costs 2 w_e F_e more, the
induced congestion one more traversal adds where the plan drives F_e times, with F the
flows of the plan's re-routed legs averaged over successive prices (the method of
successive averages of traffic assignment, which keeps the legs crowding one lift from
all moving to the next). Those prices make a plain matrix of leg costs, searched as fast
as the static costs, and every plan the search hands back is re-routed and costed
exactly (:func:`rerouted`). All of it lives on the contracted graph: a chain's edges
are always driven together, so its traversals are one count and its weight the sum of
its edges'.
"""

from __future__ import annotations

import time

import numpy as np

from service.aco.routes import FleetData, make_data
from service.aco.trips import LegPaths
from service.domain import cost as cm
from service.domain.contraction import best_response_legs, leg_super_arcs, route_on_time, tree_sums
from service.domain.graph import dijkstra_places
from service.domain.problem import Problem
from service.domain.schemas import EdgePosition, PlanRequest, Unassigned
from service.domain.errors import InvalidRequest
from service.planning import timing
from service.planning.report import PlannedRoute
from service.planning.underway import Underway, first_stops, fixed_load, prefix_distance

_EPS = 1e-9
# Best-response sweeps over a plan's legs at most; they end as soon as one changes no leg,
# so a plan that settles sooner pays nothing more. Three (as before) left one warehouse
# plan in ten of the tuning seeds 0.6% above where its legs settle (tight-k30 seed 2).
REROUTE_ROUNDS = 10
_MAX_LEG_TIME = 1e12  # as the schema bounds windows: a route's sums of times stay exact


def interaction_weights(problem: Problem, request: PlanRequest) -> np.ndarray | None:
    """w_e = t_e * delta * kappa / cap_e per request edge, or None when routes cannot
    congest each other (no graph, kappa = 0 or delta = 0)."""
    g = problem.graph
    kappa = request.cost_model.agv_traffic
    if g is None or kappa <= 0 or g.delta <= 0:
        return None
    w = cm.edge_congestion(g.edge_time, kappa, g.edge_capacity, g.delta)
    return w if w.max() > 0 else None


def capacities(request: PlanRequest) -> np.ndarray:
    """(K, 3) each AGV's weight, size and items capacity, inf where it has none."""
    assert request.agvs is not None
    return np.array([[np.inf if v is None else v for v in (a.capacity.weight, a.capacity.size, a.capacity.items)]
                     for a in request.agvs], dtype=np.float64)


def fleet_data(problem: Problem, request: PlanRequest,
               moving: Underway | None = None) -> tuple[FleetData, list[Unassigned]]:
    """The solver's problem over all places on the static leg costs, and the cargo no AGV
    can serve on its own. AGVs under way (``moving``) start the search at their last
    committed stop with the capacity and distance their prefix and cargo on board leave;
    those cargo are not planned."""
    assert request.agvs is not None and problem.agv_start is not None and problem.agv_end is not None
    agvs, n, p = request.agvs, problem.n, problem.n_places
    cap = capacities(request)
    max_distance = np.array([np.inf if a.max_distance is None else a.max_distance for a in agvs])
    demand = np.zeros((p, 3))
    demand[1:n, 0] = [c.weight for c in request.cargo]
    demand[1:n, 1] = [c.size for c in request.cargo]
    demand[1:n, 2] = 1.0
    drop = problem.drop_place if problem.drop_place is not None else np.full(n, -1)
    orders = np.flatnonzero(drop >= 0)
    demand[drop[orders]] = -demand[orders]  # a drop unloads what its pick loaded

    start, end = problem.agv_start.copy(), problem.agv_end
    load0 = np.zeros((len(agvs), 3))
    if moving is not None:
        for k in range(len(agvs)):
            # Cargo on board rides to the end (less capacity); a transport order on board
            # is in the load only until its drop.
            kept = [p for p in moving.on_board[k] + moving.committed[k]
                    if not problem.is_drop(p) and request.cargo[p - 1].deliver_to is None]
            cap[k] -= fixed_load(problem, kept)
            load0[k] = fixed_load(problem, moving.carrying[k])
            max_distance[k] -= prefix_distance(problem, int(start[k]), moving.committed[k])
            if moving.committed[k]:
                start[k] = moving.committed[k][-1]
    clock = _Clock(problem, request, start, moving) if request.timed else None
    fits = (demand[None, 1:n, :] <= cap[:, None, :] + _EPS).all(axis=2)  # (K, cargo)
    last = np.where(drop >= 0, drop, np.arange(n))[1:]  # where a cargo leaves the AGV: its drop, or the end
    out, back = problem.distance[start][:, 1:n], problem.distance[last][:, end].T
    carry = problem.distance[np.arange(1, n), last]  # pick -> drop (0 without a drop)
    reach = np.isfinite(out) & np.isfinite(back)
    within = out + carry[None, :] + back <= max_distance[:, None] + _EPS
    in_window, in_shift = clock.alone(start, end, last) if clock is not None else (True, True)
    unassigned: list[Unassigned] = []
    plannable = np.zeros(n - 1, dtype=bool)
    fixed = moving.fixed if moving is not None else set()
    for k, c in enumerate(request.cargo):
        if k + 1 in fixed:  # on board or committed: not the search's to plan
            continue
        if not fits[:, k].any():
            reason, why = "exceeds_capacity", "heavier or larger than any AGV carries"
        elif not (fits[:, k] & reach[:, k]).any():
            reason, why = "unreachable", "no AGV that can carry it can reach it and get to its end"
        elif not (able := fits[:, k] & reach[:, k] & within[:, k]).any():
            reason, why = "max_distance", "every AGV that can carry it would drive beyond its max_distance"
        elif clock is not None and not (able & in_window[:, k]).any():
            reason, why = "time_window", "no AGV that can carry it reaches it before its window's due"
        elif clock is not None and not (able & in_window[:, k] & in_shift[:, k]).any():
            reason, why = "shift", "no AGV that reaches it in its window gets back before its shift ends"
        else:
            plannable[k] = True
            continue
        unassigned.append(Unassigned(id=c.id, reason=reason, message=f"cargo {c.id!r}: {why}"))
    priority = np.zeros(p)
    priority[1:n] = np.where(plannable, [c.priority for c in request.cargo], 0.0)
    # An order's pick and drop share its priority, so that an unserved order counts it once.
    priority[orders] /= 2.0
    priority[drop[orders]] = priority[orders]
    drop_of = np.full(p, -1, np.int32)
    drop_of[orders] = drop[orders]
    pin = np.full(p, -1, np.int32)
    for k, carried in enumerate(moving.carrying if moving is not None else []):
        for q in carried:  # its drop alone, by this AGV
            drop_of[q], pin[drop[q]] = -1, k
            priority[drop[q]] = request.cargo[q - 1].priority
    # An AGV under way, or on an edge it must finish, drives even with nothing to plan.
    on_edge = np.array([isinstance(a.position, EdgePosition) for a in agvs])
    drives = (moving.moving() if moving is not None else np.zeros(len(agvs), bool)) | on_edge
    data = make_data(problem.cost, problem.distance, demand, priority, start.astype(np.int32),
                     end.astype(np.int32), cap, max_distance, drives,
                     **(clock.data() if clock is not None else {}), drop_of=drop_of, pin=pin, v_load0=load0,
                     **_baseline_places(request, p))
    return data, unassigned


def _baseline_places(request: PlanRequest, n_places: int) -> dict:
    """The change penalty's arrays for :func:`make_data`: each cargo's AGV and rank in the
    baseline (at its pick, where it is a transport order); nothing without a penalty."""
    if request.baseline is None or request.baseline.routes is None or request.cost_model.change_penalty <= 0:
        return {}
    assert request.agvs is not None
    vehicle = {a.id: k for k, a in enumerate(request.agvs)}
    ranks = first_stops(request.baseline.routes)
    base_v = np.full(n_places, -1, np.int32)
    base_i = np.zeros(n_places, np.int32)
    for x, c in enumerate(request.cargo, start=1):
        if c.id in ranks:
            base_v[x], base_i[x] = vehicle[ranks[c.id][0]], ranks[c.id][1]
    return {"base_vehicle": base_v, "base_rank": base_i, "change_penalty": request.cost_model.change_penalty}


class _Clock:
    """A timed request's travel times, windows and shifts, as the search takes them. An
    AGV under way is timed from when it leaves its last committed stop."""

    def __init__(self, problem: Problem, request: PlanRequest, start: np.ndarray, moving: Underway | None):
        self.time = timing.travel_times(problem, request)
        with np.errstate(invalid="ignore"):
            if (self.time[np.isfinite(problem.distance)] > _MAX_LEG_TIME).any():
                raise InvalidRequest("out_of_range", f"legs that take longer than {_MAX_LEG_TIME:g} (distance / "
                                     "speed, or the given durations)", "cost_model.speed")
        self.service = timing.service_times(problem, request)
        self.ready, self.due = timing.windows(problem, request)
        # Soft windows: no due binds the search; a start after it costs lateness x priority.
        self.late_weight = None
        if request.cost_model.lateness > 0:
            self.soft_due, self.due = self.due, np.full_like(self.due, np.inf)
            cargo = np.array([problem.cargo_at(p) for p in range(problem.n_places)])
            priority = np.array([0.0, *(c.priority for c in request.cargo)])
            self.late_weight = np.where(cargo > 0, request.cost_model.lateness * priority[cargo], 0.0)
        self.shift = timing.shifts(request)
        self.pace = timing.paces(request)
        self.n = problem.n
        if moving is not None:
            drives = moving.moving() | np.array([isinstance(a.position, EdgePosition) for a in request.agvs])
            for k, stops in enumerate(moving.committed):
                if stops or drives[k] and not moving.carrying[k]:  # to its end, whatever the plan adds
                    self.shift[k, 0] = self._leaves(int(problem.agv_start[k]), stops, self.shift[k, 0], k,
                                                    int(problem.agv_end[k]))

    def _leaves(self, place: int, stops: list[int], t: float, k: int, end: int) -> float:
        """When AGV k leaves the last of its committed stops, served in order from ``place``
        at time t; a committed stop it cannot reach in its window, or after which it
        cannot be back at ``end`` before its shift ends, is a 422."""
        for p in stops:
            t = max(self.ready[p], t + self.pace[k] * self.time[place, p])
            if t > self.due[p] + _EPS:
                raise InvalidRequest("committed_late", f"AGV {k}'s committed stops cannot all be served inside "
                                     "their windows, in that order", f"agvs[{k}].committed")
            t += self.service[p]
            place = p
        if t + self.pace[k] * self.time[place, end] > self.shift[k, 1] + _EPS:
            if stops:
                raise InvalidRequest("committed_late", f"AGV {k} cannot serve its committed stops and be back "
                                     "at its end before its shift ends", f"agvs[{k}].committed")
            raise InvalidRequest("shift_too_short", f"AGV {k} cannot drive from its position to its end "
                                 "before its shift ends", f"agvs[{k}].shift")
        return t

    def alone(self, start: np.ndarray, end: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, cargo) whether each AGV alone serves each cargo (a transport order: its pick,
        then its drop, ``last``: each cargo's place that it leaves the AGV at) before its due,
        and (K, cargo) whether it then gets back before its shift ends."""
        n = self.n
        pace = self.pace[:, None]
        at = np.maximum(self.ready[None, 1:n], self.shift[:, :1] + pace * self.time[start][:, 1:n])
        in_window = at <= self.due[None, 1:n] + _EPS
        picks = np.arange(1, n)
        at_drop = np.maximum(self.ready[None, last], at + self.service[None, picks] + pace * self.time[picks, last])
        at_drop = np.where(last == picks, at, at_drop)  # no drop: the pick is the last of it
        in_window &= at_drop <= self.due[None, last] + _EPS
        back = at_drop + self.service[None, last] + pace * self.time[last][:, end].T
        return in_window, back <= self.shift[:, 1:] + _EPS

    def data(self) -> dict:
        soft = {} if self.late_weight is None else {"late_weight": self.late_weight, "soft_due": self.soft_due}
        return {"time": self.time, "ready": self.ready, "due": self.due, "service": self.service,
                "v_shift": self.shift, "v_speed": 1.0 / self.pace, **soft}


class CongestionPrices:
    """Leg costs with the congestion between routes priced in, for plans of one request.

    ``update`` adds a plan's re-routed flows to the running mean; ``data`` is the search's
    problem under the mean's prices: each leg on its cheapest path when a traversal of
    chain e costs its routing weight plus 2 w_e F_e, its cost the leg's handling along
    that path plus the path's congestion and prices. With ``static_paths`` (a timed plan,
    whose windows hold on its legs' static paths) each leg keeps its static path and only
    its prices change, and the search keeps the clock of ``base``."""

    def __init__(self, problem: Problem, request: PlanRequest, static_paths: bool = False):
        g, c = problem.graph, problem.contracted
        w = interaction_weights(problem, request)
        assert w is not None and c is not None and problem.paths is not None
        self.problem, self.request, self.static_paths = problem, request, static_paths
        self.w_chain = c.per_chain(g, w)
        self.size, self.weight, self.special = problem.attributes.T
        self.mean: np.ndarray | None = None
        self.updates = 0

    def update(self, flow: np.ndarray) -> None:
        """Average in one plan's traversals per chain (:func:`chain_flow`)."""
        self.updates += 1
        flow = flow.astype(np.float64)
        self.mean = flow if self.mean is None else self.mean + (flow - self.mean) / self.updates

    def data(self, base: FleetData) -> FleetData:
        """``base`` (customers, vehicles, limits) over the priced leg costs and distances."""
        c, paths, m = self.problem.contracted, self.problem.paths, self.request.cost_model
        price = 2.0 * self.w_chain[c.chain] * (self.mean[c.chain] if self.mean is not None else 0.0)
        if self.static_paths:  # the paths' trees are the problem's: sum the prices along them
            distance = paths.distance
            congestion = tree_sums(paths.pred, c.tail, np.ascontiguousarray(c.congestion + price), paths.nodes)
        else:
            distance, congestion, _ = dijkstra_places(
                c.indptr, c.indices, np.ascontiguousarray(c.weight + price), c.length,
                np.ascontiguousarray(c.congestion + price), paths.nodes, paths.nodes)
        cost = cm.leg_cost(cm.handling(distance, self.size, self.weight, self.special, m.alpha, m.beta, m.gamma),
                           congestion)
        k = base.cost.shape[0]
        start, end = base.loc[k::2], base.loc[k + 1::2]
        moving = (base.cost[start, end] > 0) & (start != end)  # their empty route was kept as a real leg
        priced = make_data(cost, distance, base.demand, base.priority, start, end, base.v_cap, base.v_maxdist,
                           moving, drop_of=base.dlv, pin=base.pin, v_load0=base.v_load0)
        # The clock (travel times, windows, shifts, paces) is the base's: the paths did not change.
        return priced._replace(time=base.time, ready=base.ready, due=base.due, svc=base.svc, timed=base.timed,
                               v_pace=base.v_pace, v_class=base.v_class, late_w=base.late_w,
                               soft_due=base.soft_due, soft=base.soft, base_v=base.base_v, base_i=base.base_i,
                               chg_w=base.chg_w)


def leg_paths(problem: Problem, request: PlanRequest, moving: Underway | None = None) -> LegPaths | None:
    """The legs' static paths and the chains' interaction weights, for pricing the congestion
    between routes exactly (:mod:`service.aco.trips`); None where routes cannot congest
    each other. An AGV under way drives its committed stops before its search's start."""
    w = interaction_weights(problem, request)
    c, paths = problem.contracted, problem.paths
    if w is None or c is None or paths is None:
        return None
    agvs = request.agvs or []
    fixed = np.zeros((len(agvs), c.n_chains))
    for k in range(len(agvs)):
        if moving is not None and moving.committed[k]:
            prefix = [int(problem.agv_start[k]), *moving.committed[k]]
            fixed[k] = chain_flow(problem, [[leg_super_arcs(c, paths, i, j) for i, j in zip(prefix[:-1], prefix[1:])]])
    return LegPaths(pred=paths.pred, tail=c.tail, chain=c.chain, nodes=paths.nodes,
                    w=c.per_chain(problem.graph, w), fixed=fixed)


def chain_flow(problem: Problem, legs: list[list[np.ndarray]]) -> np.ndarray:
    """Traversals per chain of the contracted graph by legs given as super-arcs."""
    c = problem.contracted
    used = [c.chain[leg] for ls in legs for leg in ls]
    return np.bincount(np.concatenate(used), minlength=c.n_chains) if used else np.zeros(c.n_chains, np.int64)


def legs_cost(problem: Problem, request: PlanRequest, routes: list[PlannedRoute], legs: list[list[np.ndarray]]) -> float:
    """The plan's cost (DESIGN.md) with its legs on the given super-arcs: each leg's handling
    along its path plus its congestion, plus the induced congestion
    sum_e w_e (F_e^2 - sum_r f_re^2), as the report computes them."""
    c, m = problem.contracted, request.cost_model
    w = c.per_chain(problem.graph, interaction_weights(problem, request))
    own = np.zeros((len(routes), c.n_chains))
    static = 0.0
    for r, (route, ls) in enumerate(zip(routes, legs)):
        if not ls:
            continue
        arcs = np.concatenate(ls)
        leg_of = np.repeat(np.arange(len(ls)), [len(leg) for leg in ls])
        length = np.bincount(leg_of, weights=c.length[arcs], minlength=len(ls))
        congestion = np.bincount(leg_of, weights=c.congestion[arcs], minlength=len(ls))
        places = np.asarray(route.places[:len(ls) + 1], np.int64)
        size, weight, special = ((problem.attributes[places[:-1]] + problem.attributes[places[1:]]) / 2).T
        static += float((cm.pair_handling(length, size, weight, special, m.alpha, m.beta, m.gamma) + congestion).sum())
        own[r] = np.bincount(c.chain[arcs], minlength=c.n_chains)
    total = own.sum(axis=0)
    return static + float(w @ (total * total - (own * own).sum(axis=0)))


class LegClock:
    """Whether a route keeps its windows and shift with its legs on given paths: a re-routed
    leg takes longer than the static path the search timed it on. A super-arc takes its
    edges' free-flow times plus the congestion of the request's own traffic, as the
    report's clock has it."""

    def __init__(self, problem: Problem, request: PlanRequest):
        self.super_time = timing.super_arc_free_flow(problem) + problem.contracted.congestion
        self.ready, self.due = timing.windows(problem, request)
        self.service = timing.service_times(problem, request)
        self.shift, self.pace = timing.shifts(request), timing.paces(request)

    def leg(self, super_arcs: np.ndarray) -> float:
        return float(self.super_time[super_arcs].sum())

    def on_time(self, k: int, places: list[int], leg_times: list[float]) -> bool:
        """Is AGV k's route through ``places``, legs taking ``leg_times``, inside every window
        and its shift? (The check re-routing makes inside its compiled sweep.)"""
        return route_on_time(np.asarray(places, np.int64), np.asarray(leg_times, np.float64), self.ready, self.due,
                             self.service, self.shift[k, 0], self.shift[k, 1], self.pace[k], _EPS)


def rerouted(problem: Problem, request: PlanRequest, routes: list[PlannedRoute], max_distance: list[float],
             deadline: float = np.inf, rounds: int = REROUTE_ROUNDS,
             clock: LegClock | None = None) -> tuple[float, list[PlannedRoute], np.ndarray]:
    """A plan with its legs re-routed (:func:`reroute_legs`): its cost, its routes with their
    arcs, and its traversals per chain."""
    legs = reroute_legs(problem, request, routes, max_distance, deadline, rounds, clock)
    assert legs is not None
    return legs_cost(problem, request, routes, legs), _with_arcs(routes, legs, problem.contracted), \
        chain_flow(problem, legs)


def route_legs(problem: Problem, routes: list[PlannedRoute]) -> list[list[np.ndarray]]:
    """Each route's legs along ``problem``'s shortest paths, as super-arcs."""
    c, paths = problem.contracted, problem.paths
    return [[leg_super_arcs(c, paths, i, j) for i, j in zip(r.places[:-1], r.places[1:])] if r.moves else []
            for r in routes]


def reroute_legs(
    problem: Problem,
    request: PlanRequest,
    routes: list[PlannedRoute],
    max_distance: list[float],
    deadline: float = np.inf,
    rounds: int = REROUTE_ROUNDS,
    clock: LegClock | None = None,
) -> list[list[np.ndarray]] | None:
    """Give each leg its cheapest path through the graph given the other routes' flow.

    With the others' flow O fixed, a leg's share of the plan cost along a path is the sum
    over its edges of l_e / (gamma * sc_ij) + con_e + 2 * w_e * O_e: its own handling and
    congestion, and the congestion it adds to the others. That is a shortest path (on the
    contracted graph, per chain), so a leg never gets worse (nor makes its route longer
    than ``max_distance``); legs are revisited until none changes, at most ``rounds``
    times and until ``deadline`` (``time.perf_counter()``).

    Legs start on ``problem``'s paths; the answer is each route's legs as super-arcs of the
    contracted graph, None where routes cannot congest each other. With a ``clock`` (a
    timed plan) a leg only takes a path that keeps its route inside its windows and shift.
    """
    w = interaction_weights(problem, request)
    g, c, paths = problem.graph, problem.contracted, problem.paths
    if w is None or g is None or c is None or paths is None:
        return None
    gamma = request.cost_model.gamma
    w2 = 2 * c.per_chain(g, w)[c.chain]
    special = problem.attributes[:, 2]
    legs = route_legs(problem, routes)
    flow = np.array([np.bincount(c.chain[np.concatenate(ls)], minlength=c.n_chains) if ls else
                     np.zeros(c.n_chains, np.int64) for ls in legs])
    total = flow.sum(axis=0)
    length = [float(sum(c.length[leg].sum() for leg in ls)) for ls in legs]
    timed = clock is not None
    super_time = clock.super_time if timed else np.zeros(len(c.length))
    ready, due, service = (clock.ready, clock.due, clock.service) if timed else (np.zeros(0),) * 3
    # Per route: its places' kept nodes, the handling divisor of each leg, its legs (as one
    # pointer and one array of super-arcs) and their travel times.
    ends, divisors, flat, times = [], [], [], []
    for route, ls in zip(routes, legs):
        places = np.asarray(route.places, np.int64)
        ends.append((paths.nodes[places[:-1]], paths.nodes[places[1:]], places))
        divisors.append(gamma * ((special[places[:-1]] + special[places[1:]]) / 2))
        flat.append((np.cumsum([0] + [len(leg) for leg in ls]), np.concatenate(ls) if ls else np.zeros(0, np.int64)))
        times.append(np.array([clock.leg(leg) for leg in ls]) if timed else np.zeros(len(ls)))
    moved_any = np.zeros(len(routes), np.bool_)
    for _ in range(rounds):
        changed = False
        for r, route in enumerate(routes):
            if not route.moves or not legs[r]:
                continue
            if time.perf_counter() > deadline:
                break
            (sources, targets, places), (ptr, arcs) = ends[r], flat[r]
            priced = w2 * (total - flow[r])[c.chain]  # the others' flow, unchanged by r's own legs
            ptr, arcs, moved, length[r] = best_response_legs(
                c.indptr, c.indices, c.tail, c.length, c.congestion, priced, divisors[r], sources, targets,
                ptr, arcs, length[r], max_distance[r], _EPS, timed, super_time, times[r], places, ready, due,
                service, *(clock.shift[r] if timed else (0.0, 0.0)), clock.pace[r] if timed else 1.0)
            if moved:
                flat[r] = ptr, arcs
                moved_any[r] = changed = True
                total -= flow[r]
                flow[r] = np.bincount(c.chain[arcs], minlength=c.n_chains)
                total += flow[r]
        if not changed or time.perf_counter() > deadline:
            break
    for r in np.flatnonzero(moved_any):
        ptr, arcs = flat[r]
        legs[r] = np.split(arcs, ptr[1:-1])
    return legs


def _with_arcs(routes: list[PlannedRoute], legs: list[list[np.ndarray]], c) -> list[PlannedRoute]:
    return [PlannedRoute(r.agv, r.places, [c.expand(leg) for leg in legs[k]] if r.moves else None, r.carried,
                         r.on_edge)
            for k, r in enumerate(routes)]
