"""One plan: request -> problem -> heuristic -> colony -> report -> response.

A request without ``agvs`` is one AGV with no capacity limit, planned by the single-tour
colony; a fleet request goes to the fleet colony, whose routes congest each other.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from service.aco import (
    Cancelled,
    Coolings,
    ColonyParams,
    MaxIterations,
    MaxRuntime,
    MultipleCriteria,
    NoImprovement,
    Result,
    solve,
    symmetric_costs,
)
from service.aco.fleet import FleetParams, solve_fleet
from service.aco.routes import legs_only, plan_penalties
from service.aco.trips import TripDescent
from service.config import Settings
from service.domain import cost as cm
from service.domain.errors import InvalidRequest, ModelUnavailable, TooLarge
from service.domain.problem import DEPOT, Problem, build_problem
from service.domain.schemas import Agv, EdgePosition, ModelRef, PlanRequest, PlanResponse, SolverReport, Unassigned
from service.planning import fleet
from service.planning.estimate import Estimate, estimate
from service.planning.report import PlannedRoute, report
from service.planning.underway import changes, check_baseline, keep_agvs, underway, warm_start

log = logging.getLogger("service.planner")

# Share of the time limit the colony may use; the rest, and the report's own estimate
# below, pay for the report.
_SOLVE_SHARE = 0.97
# Writing the report costs about this much per stop (per leg): a graph leg carries some
# 25 edge records (measured: 12 ms for 100 stops, 120 ms for 500); a metric leg one.
_REPORT_S_PER_STOP = {True: 2.5e-4, False: 2e-5}
# Once a plan's legs are known, its report's cost is: about 25 us a leg and 3.6 us an edge
# record (a least-squares fit over the reports of five fleet kinds, 6.5-18.5 ms each; the
# per-stop bound above had kept 2.5-5x what they took). A fleet search that re-routes its
# phases' plans keeps twice that from its first phase on.
_REPORT_S_PER_LEG = 2.5e-5
_REPORT_S_PER_EDGE = 3.6e-6
# A fleet search whose routes congest each other stops at the first share of the limit;
# re-routing the legs of each phase's plan may go on until the second. One whose routes
# cannot (no graph, no AGV traffic) re-routes nothing and takes _SOLVE_SHARE. Re-routing
# a plan took 16 ms at 100 cargo and 28 ms at 300 (a default plan's profile), so 0.9 and
# 0.95 had left half a second of a 5 s limit unused.
_FLEET_SOLVE_SHARE = 0.96
_FLEET_REROUTE_SHARE = 0.98
# Where in its schedule a fleet search whose routes congest each other starts a new phase
# on leg costs re-priced by the flows of the plans so far (fleet.CongestionPrices): static
# costs until 0.2, then eight phases. Tuned on the fleet families' tuning seeds.
_FLEET_PRICE_AT = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
# A phase costs more than its annealing: a new search's set-up, its ants, and its plan's
# re-routing. A timed phase starts only where its share of the time is at least this many
# times the most a phase has cost besides its annealing, else the next phase takes its share
# too: at a 200 ms re-plan of 300 orders, nine phases had left the annealing 25 of the 200
# ms (about 15 ms a phase besides 3-5 ms of annealing). On the backlog states of bench.replan's
# tuning seeds (26, 200 ms), 0 / 1 / 2 / 4: 1.0021 / 0.9985 / 1.0002 / 1.0018 of the 5 s plans.
_PHASE_OVERHEAD_SHARE = 1.0


def _first_cooling(stop: MultipleCriteria, schedule: Callable[[], float]) -> Callable[[], float]:
    """``schedule``, but over the first of a converging search's coolings only (1 after it):
    the phases of a fleet search all lie in its first cooling, or in its time limit."""
    coolings = [c for c in stop.criteria if isinstance(c, Coolings)]
    if not coolings:
        return schedule
    first = coolings[0]
    return lambda: schedule() if first.coolings == 0 else 1.0


class _Phase:
    """The stop of one phase of a fleet search: the request's ``stop``, or ``schedule``
    reaching ``until``; ``outer`` says whether the request's stop said so (then no phase
    follows). Work and progress go to and come from the request's stop."""

    def __init__(self, stop: MultipleCriteria, schedule: Callable[[], float], until: float):
        self.stop, self.schedule, self.until = stop, schedule, until
        self.outer = False

    def __call__(self, best_cost: float) -> bool:
        self.outer = self.stop(best_cost)
        return self.outer or self.schedule() >= self.until

    def progress(self) -> float:
        # 1 once the phase's share is reached, so its annealing chain ends there and not at
        # the end of the iteration: a first chain of 3,000 steps had carried a 200 ms
        # re-plan's static phase to the time limit, leaving its only re-routing 4 ms.
        return 1.0 if self.schedule() >= self.until else self.stop.progress()

    def remaining(self) -> float:
        return self.stop.remaining()

    def cut_short(self) -> bool:
        return self.outer and self.stop.cut_short()

    def add_work(self, steps: int) -> None:
        self.stop.add_work(steps)


class NeuralHeuristic(Protocol):
    """What the planner needs of a learned heuristic (see service.store)."""

    ref: ModelRef
    beta: float  # exponent of the heuristic in Eq. 2

    def heuristic(self, problem: Problem, capacity: np.ndarray | None = None) -> np.ndarray:
        """(n, n) heuristic over the stops; legs off the candidate graph near zero. A fleet
        model reads the AGVs' (K, 3) capacities too (None: a single route's request)."""
        ...


class ModelSource(Protocol):
    def get(self, version: int | None, purpose: str = "route") -> NeuralHeuristic:
        """The model a request of ``purpose`` plans with; raises InvalidRequest for an
        unknown version or one of another purpose."""
        ...


StoppedBy = Literal["time_limit", "iterations", "converged", "exact", "cancelled", "running"]


@dataclass(frozen=True)
class Progress:
    """Where a running plan stands; ``best()`` builds the best plan so far as a response
    (a report's worth of work: call it only when it will be used, and within the call)."""

    iterations: int
    best_cost: float
    elapsed_ms: float
    best: Callable[[], PlanResponse]


class Planner:
    """Turns validated requests into plans. Thread-safe: it holds no per-plan state."""

    def __init__(self, settings: Settings, models: ModelSource | None = None):
        self.settings = settings
        self.models = models

    def check(self, request: PlanRequest) -> None:
        """Refuse now (ServiceError) what :meth:`plan` would refuse before searching: the
        limits, the model, and everything building the problem checks."""
        check_limits(self.settings, request)
        check_baseline(request)
        single = request.agvs is None
        request = fleet_of_one_if_needed(request)
        self._model(request)
        problem = build_problem(request, single_route=single)
        if request.agvs is not None:
            fleet.fleet_data(problem, request, underway(problem, request))

    def plan(
        self,
        request: PlanRequest,
        start: float | None = None,
        *,
        plan_id: str | None = None,
        cancel: threading.Event | None = None,
        on_progress: Callable[[Progress], None] | None = None,
    ) -> PlanResponse:
        """Plan one request; the clock of its time limit starts at ``start`` (the
        request's arrival, ``time.perf_counter()`` seconds; default now).

        ``plan_id`` names the plan (default a new id); setting ``cancel`` stops the search
        and returns the best plan so far (stopped_by 'cancelled'); ``on_progress`` hears
        of every iteration.

        Raises
        ------
        ServiceError
            InvalidRequest for anything in the request that cannot be planned, naming the
            field; TooLarge beyond the size limits; ModelUnavailable without a model.
        """
        start = time.perf_counter() if start is None else start
        check_limits(self.settings, request)
        check_baseline(request)
        single = request.agvs is None
        request = fleet_of_one_if_needed(request)
        opts = request.solver
        seed = opts.seed if opts.seed is not None else int(np.random.default_rng().integers(2**32))
        limit_ms = time_limit_ms(self.settings, request)
        # Resolve the model before the clock-heavy work, so a bad version fails fast.
        model, model_warning = self._model(request)

        problem = build_problem(request, single_route=single)
        eta = None  # the expert heuristic, 1 / cost (Eq. 7), computed where it is used
        if model is not None:  # the network scores the stops; AGV terminals keep Eq. 7
            stops = model.heuristic(problem, fleet.capacities(request) if request.agvs is not None else None)
            if problem.cost.shape[0] == problem.n:
                eta = stops
            else:
                eta = cm.expert_heuristic(problem.cost)
                eta[: problem.n, : problem.n] = stops
        budget = (limit_ms or self.settings.max_time_limit_ms) / 1000.0

        fleet_plan = request.agvs is not None
        converging = opts.stop_when_converged and (opts.time_limit_ms is not None or opts.iterations is None)

        reserve = min(0.3 * budget, _REPORT_S_PER_STOP[problem.graph is not None] * reported_stops(problem, request))

        def stop(share: float) -> MultipleCriteria:
            criteria: list = [MaxRuntime(budget * share - reserve, start=start)]
            if opts.iterations is not None:
                criteria.append(MaxIterations(opts.iterations))
            if converging and fleet_plan:
                criteria.append(fleet_coolings(self.settings, len(request.cargo)))
            elif converging:
                k, f = converge_rule(self.settings, problem.cost)
                criteria.append(NoImprovement(k, f, start=start))
            if cancel is not None:
                criteria.append(Cancelled(cancel))
            return MultipleCriteria(criteria)

        def schedule(criteria: MultipleCriteria):
            """Without a time limit the iteration count alone paces the search, so a seeded
            plan bounded by iterations is the same on any machine."""
            if opts.time_limit_ms is None and opts.iterations is not None:
                return criteria.criteria[1].progress
            return criteria.progress

        beta = model.beta if model is not None else None
        built = time.perf_counter()
        warnings = [model_warning] if model_warning else []
        if built - start > budget:
            warnings.append(f"building the stop-to-stop costs took {1000 * (built - start):.0f} ms, more than "
                            f"the time limit of {1000 * budget:.0f} ms: the plan is the first valid one")
        plan_id = plan_id or uuid.uuid4().hex

        def respond(routes, unassigned, iterations, ants, stopped) -> PlanResponse:
            planned, totals = report(problem, request, routes, unassigned)
            return PlanResponse(
                plan_id=plan_id,
                model=model.ref if model is not None else None,
                routes=planned,
                unassigned=unassigned,
                totals=totals,
                changes=changes(request, planned, unassigned),
                solver=SolverReport(
                    heuristic="neural" if model is not None else "expert", iterations=iterations,
                    elapsed_ms=round((time.perf_counter() - start) * 1000.0, 3), ants=ants, seed=seed,
                    local_search=opts.local_search, time_limit_ms=limit_ms, stopped_by=stopped,
                    warnings=warnings,
                ),
            )

        def heard(iterations: int, cost: float, best: Callable[[], PlanResponse]) -> None:
            if on_progress is not None:
                on_progress(Progress(iterations, cost, (time.perf_counter() - start) * 1000.0, best))

        if not fleet_plan:
            params = self._params(request, problem.n, beta, converging)
            criteria = stop(_SOLVE_SHARE)

            def observe(it: int, cost: float, tour: np.ndarray) -> None:
                heard(it, cost, lambda: respond(
                    [PlannedRoute(agv=0, places=[*np.roll(tour, -int(np.flatnonzero(tour == 0)[0])).tolist(), 0])],
                    [], it, params.n_ants, "running"))

            result = solve(problem.cost, eta, params, criteria, seed=seed,
                           observer=observe if on_progress is not None else None)
            routes = [PlannedRoute(agv=0, places=[*result.tour.tolist(), 0])]
            unassigned: list[Unassigned] = []
            iterations, ants = result.iterations, params.n_ants
            stopped = _stopped_by(result, opts.iterations, criteria)
            if result.phase != "colony" and not result.exact:
                what = "the greedy tour" if result.phase == "greedy" else "the greedy tour after local search"
                warnings.append(f"the time limit left no room for the colony: the plan is {what}")
        else:
            congests = fleet.interaction_weights(problem, request) is not None
            criteria = stop(_FLEET_SOLVE_SHARE if congests else _SOLVE_SHARE)
            routes, unassigned, iterations, ants, stopped = self._plan_fleet(
                problem, request, eta, beta, criteria, schedule(criteria), seed, congests,
                deadline=start + budget * _FLEET_REROUTE_SHARE - reserve, reserve=reserve,
                heard=heard if on_progress is not None else None, respond=respond,
            )

        response = respond(routes, unassigned, iterations, ants, stopped)
        log.info("planned %d stops on %d routes in %.1f ms, cost %.4f",
                 problem.n - 1, response.totals.agvs_used, response.solver.elapsed_ms, response.totals.cost)
        return response

    def _plan_fleet(self, problem, request, eta, beta, stop, schedule, seed, congests, deadline, reserve, heard,
                    respond):
        agvs = request.agvs
        moving = underway(problem, request)
        data, unassigned = fleet.fleet_data(problem, request, moving)
        o = request.solver
        params = FleetParams(
            n_ants=o.ants or FleetParams.n_ants,
            local_search=o.local_search,
            candidates=self.settings.candidates,
            beta=beta if beta is not None else FleetParams.beta,
            resume_from_best=congests,
            # The route pool where it was measured to pay (bench/RESULTS.md, "A route pool"): on
            # static warehouse costs and CVRPLIB X. Where routes congest each other the search
            # runs in phases on new prices, and a pool shared by them found no cheaper plan
            # (+0.06% +- 0.34, 30 tuning pairs at 5 s, against -0.24% +- 0.25 static), nor did one
            # in the first phase alone, on static costs (-0.04% +- 0.15 tuning, +0.07% +- 0.17
            # report seeds). With windows or transport orders it tied on tuning instances of
            # Solomon and Li & Lim.
            route_pool=not (congests or data.timed[0] or data.paired[0]),
        )

        def bare(plans: list[list[int]]) -> list[PlannedRoute]:
            """The whole routes: from each AGV's position through its committed stops, then
            the search's, to its end."""
            return [PlannedRoute(agv=a.id, places=[int(problem.agv_start[k]), *moving.committed[k], *stops,
                                                   int(problem.agv_end[k])], carried=tuple(moving.on_board[k]),
                                 on_edge=isinstance(a.position, EdgePosition))
                    for k, (a, stops) in enumerate(zip(agvs, plans))]

        why_full = "capacity, distance or time windows and shifts" if request.timed else "capacity or distance"

        def unserved_as_unassigned(places: list[int]) -> list[Unassigned]:
            ids = problem.stop_ids
            stops = dict.fromkeys(problem.cargo_at(p) for p in places)  # an order's pick and drop: one cargo
            left = unassigned + [
                Unassigned(id=ids[p], reason="fleet_capacity",
                           message=f"cargo {ids[p]!r}: the fleet is full ({why_full}) without it")
                for p in stops
            ]
            order = {c.id: k for k, c in enumerate(request.cargo)}
            return sorted(left, key=lambda u: order[u.id])

        done = 0

        def observe(it: int, cost: float, best) -> None:
            def interim() -> PlanResponse:
                plans, unserved = best()
                return respond(bare(plans), unserved_as_unassigned(unserved), done + it, params.n_ants, "running")
            heard(done + it, cost, interim)

        # Where routes congest each other, the search runs in phases: static costs first,
        # then leg costs with the congestion priced in by the flows of the plans so far
        # (fleet.CongestionPrices), re-priced at each phase; every phase's plan is re-routed
        # and costed exactly, and the cheapest is the answer.
        # A timed plan's search times its legs on their static paths, so its phases price the
        # flows along those paths, and a leg re-routes only where its route stays on time
        # (fleet.LegClock). Pricing the re-routed paths instead cost 1.7 points on the
        # transport family's tuning seeds (bench.transport).
        prices = fleet.CongestionPrices(problem, request, static_paths=request.timed) if congests else None
        clock = fleet.LegClock(problem, request) if congests and request.timed else None
        # Transport orders: whole trips, and orders, move between routes priced by the exact
        # congestion, which a route's own traversals do not add to (the search's one price
        # per traversal cannot see it). Only where a route's cost is its legs: the moves do
        # not price lateness past a soft window nor a change penalty.
        paths = fleet.leg_paths(problem, request, moving) if congests and data.paired[0] and legs_only(data) else None
        trips = TripDescent(data, paths) if paths is not None else None
        limits = [np.inf if a.max_distance is None else a.max_distance for a in agvs]
        bounds = [*_FLEET_PRICE_AT, None] if congests else [None]
        best = None  # ((unserved priority, cost), routes, unserved)
        plans = initial = warm_start(request, data, moving)  # the baseline, where there is one
        by_iterations = o.time_limit_ms is None and o.iterations is not None  # the same plan on any machine
        phase_clock = _first_cooling(stop, schedule)
        limit = next(c for c in stop.criteria if isinstance(c, MaxRuntime))
        longest = 0.0  # the longest re-routing of a phase's plan so far
        overhead = 0.0  # the most a phase has cost besides its annealing
        kept = reserve  # the time kept for the report
        needed = 0.0
        searching, at_search = time.perf_counter(), phase_clock()
        for phase, until in enumerate(bounds):
            if until is not None and phase > 0:
                at = phase_clock()
                if at >= until:
                    continue  # its share of the first cooling has passed (a long iteration, or the cooling is done)
                # The phase's time at the pace its clock has gone so far (a clock of work or of time).
                pace = (time.perf_counter() - searching) / max(at - at_search, 1e-9)
                if not by_iterations:
                    if (until - at) * pace < _PHASE_OVERHEAD_SHARE * overhead:
                        continue
                    if (1.0 - until) * pace - longest < _PHASE_OVERHEAD_SHARE * overhead:
                        # Too little would be left after it for another phase, whose set-up
                        # would then run past the re-routing deadline: this one is the last.
                        until = None
            if until is None and longest > 0:
                # The last phase's plan is re-routed after it, so its search ends the longest
                # re-routing so far before the re-routing deadline. A timed plan's re-routing
                # checks its windows leg by leg: 0.1-0.17 s at 200 orders, against 0.03 s for
                # an untimed plan of 300 cargo, which fits between the two shares.
                limit.seconds = min(limit.seconds, deadline - limit.start - longest)
            phase_stop = stop if until is None else _Phase(stop, phase_clock, until)
            if phase > 0:  # the costs change: no cooling compares its best with an earlier phase's
                for c in stop.criteria:
                    if isinstance(c, Coolings):
                        c.rebase()
            phase_began = time.perf_counter()
            result = solve_fleet(data if phase == 0 else prices.data(data), eta, params, phase_stop,
                                 seed=seed + phase, schedule=schedule,
                                 observer=observe if heard is not None else None, initial=plans,
                                 timed_chain=not by_iterations)
            done += result.iterations
            began = time.perf_counter()
            plans = keep_agvs(data, result.routes if trips is None else trips(result.routes)[0], initial)
            if prices is not None:
                cost, routes, flow = fleet.rerouted(problem, request, bare(plans), limits, deadline, clock=clock)
                longest = max(longest, time.perf_counter() - began)
                # The report's time, from the legs of the largest plan so far, replaces the
                # per-stop bound it was kept by: the rest goes back to the search.
                needed = max(needed, min(reserve, report_seconds(routes)))
                limit.seconds += kept - needed
                deadline += kept - needed
                kept = needed
                # Re-routing keeps every service start that was on time on time, and a late route's
                # legs unless a path makes it on time: its lateness is at most the search's.
                cost += plan_penalties(data, plans)
                key = (float(data.priority[result.unserved].sum()), cost)
                if best is None or key < best[0]:
                    best = (key, routes, result.unserved)
                prices.update(flow)
                overhead = max(overhead, time.perf_counter() - phase_began - result.annealing)
            if until is None or phase_stop.outer:
                break
        routes, unserved = (best[1], best[2]) if best is not None else (bare(plans), result.unserved)
        for p in unserved:
            if data.pin[p] >= 0:  # an order on board cannot be left behind
                k = int(data.pin[p])
                raise InvalidRequest("undeliverable", f"AGV {agvs[k].id!r} carries cargo "
                                     f"{problem.stop_ids[problem.cargo_at(p)]!r} and no plan found drops it "
                                     "inside its deliver_window and the AGV's shift", f"agvs[{k}].on_board")
        stopped = _stopped_by(None, o.iterations, stop, done)
        return routes, unserved_as_unassigned(unserved), done, params.n_ants, stopped

    def _model(self, request: PlanRequest) -> tuple[NeuralHeuristic | None, str | None]:
        """The network a request plans with (None: Eq. 7) and, where ``auto`` chose the
        network but none is loaded, the warning that says it planned with Eq. 7."""
        opts = request.solver
        if opts.heuristic == "expert" or (opts.heuristic == "auto" and not neural_by_default(request)):
            return None, None
        if self.models is not None:
            try:
                return self.models.get(opts.model_version, "fleet" if request.agvs is not None else "route"), None
            except ModelUnavailable:
                if opts.heuristic == "neural":
                    raise
        elif opts.heuristic == "neural":
            raise ModelUnavailable("no_model", "no model is loaded: use heuristic 'expert'", "solver.heuristic")
        return None, "heuristic auto chose the network for this request, but no model is loaded: planned with Eq. 7"

    def _params(self, request: PlanRequest, n: int, beta: float | None, converging: bool) -> ColonyParams:
        """Colony settings for the request. A converging search stops at its first plateau,
        which Lin-Kernighan chains reach no sooner: 200 cargo took 2.5 times as long with
        them (bench/RESULTS.md), so only searches that run to their limit use them."""
        o = request.solver
        default_ants = ColonyParams.n_ants if o.local_search else max(16, min(64, n))
        return ColonyParams(
            n_ants=o.ants or default_ants,
            local_search=o.local_search,
            candidates=self.settings.candidates,
            beta=beta if beta is not None else ColonyParams.beta,
            lin_kernighan=not converging,
        )


def report_seconds(routes: list[PlannedRoute]) -> float:
    """Twice the time the report of these routes, their legs on their arcs, is expected to
    take (``_REPORT_S_PER_LEG``, ``_REPORT_S_PER_EDGE``)."""
    legs = sum(len(r.places) - 1 for r in routes if r.moves)
    edges = sum(len(a) for r in routes if r.moves and r.arcs for a in r.arcs)
    return 2.0 * (_REPORT_S_PER_LEG * legs + _REPORT_S_PER_EDGE * edges)


def reported_stops(problem: Problem, request: PlanRequest) -> int:
    """At most how many stops the plan's report lists (the depot counted), for the time
    kept for writing it: every stop, or, where every AGV has an items capacity and nothing
    is a transport order (what is picked rides to the route's end), the items the fleet
    can still take. A re-plan of 300 open orders on 30 AGVs of 4 reports at most 120 of
    them, and kept 60 of its 200 ms for a report that took 12."""
    if request.agvs is None or request.transport:
        return problem.n
    free = 0
    for a in request.agvs:
        if a.capacity.items is None:
            return problem.n
        free += max(0, a.capacity.items - len(a.on_board))
    return min(problem.n, free + 1)


def neural_by_default(request: PlanRequest) -> bool:
    """The default heuristic rule (``heuristic: "auto"``; README, "Which heuristic", from
    bench/RESULTS.md, "The learned heuristic earns its place"): the network where it
    measurably beats Eq. 7, a single route searched without local search; Eq. 7 wherever
    the network showed no gain (local search on, at any budget, and fleets). ``request``
    as planned (after :func:`fleet_of_one_if_needed`)."""
    return request.agvs is None and not request.solver.local_search


def fleet_of_one_if_needed(request: PlanRequest) -> PlanRequest:
    """A request with time windows or transport orders but no AGVs is planned as a fleet of
    one (only the fleet search keeps a clock and orders): one AGV with no capacity limit,
    starting and ending at the depot. It is still a single route's request: build its
    problem with ``single_route`` (a cargo the depot cannot reach is a 422, as without
    windows)."""
    if request.agvs is not None or not (request.timed or request.transport):
        return request
    return request.model_copy(update={"agvs": [Agv(id=0)]})


def converge_patience(iterations: int, n: int, stops_per_iteration: int) -> int:
    """Iterations without a better plan before a search of n stops has converged: at least
    ``iterations``, and one per ``stops_per_iteration`` stops on larger searches."""
    return max(iterations, math.ceil(n / stops_per_iteration))


def converge_rule(settings: Settings, cost: np.ndarray) -> tuple[int, float]:
    """(iterations, share of the time spent) of the convergence stop over ``cost``: more
    patient on asymmetric costs, whose local search has fewer moves."""
    s = settings
    k, share = ((s.converge_iterations, s.converge_share) if symmetric_costs(cost)
                else (s.converge_iterations_asymmetric, s.converge_share_asymmetric))
    return converge_patience(k, cost.shape[0], s.converge_stops_per_iteration), share


def fleet_coolings(settings: Settings, n_cargo: int) -> Coolings:
    """The convergence stop of a fleet search of ``n_cargo`` cargo (:class:`Coolings`).

    Its first cooling is quadratic in the cargo, as a step's recreate scans every route:
    20 cargo take 5,000 steps, 100 cargo 100,000; later coolings double, until one takes
    less than ``fleet_converge_tolerance`` off the best cost."""
    s = settings
    first = max(s.fleet_converge_min_steps, math.ceil(s.fleet_converge_steps_per_pair * n_cargo * n_cargo))
    return Coolings(first, growth=2.0, tolerance=s.fleet_converge_tolerance)


def time_limit_ms(settings: Settings, request: PlanRequest) -> int | None:
    """The request's time limit: its own, else the default unless it caps iterations."""
    opts = request.solver
    if opts.time_limit_ms is None and opts.iterations is None:
        return settings.default_time_limit_ms
    return opts.time_limit_ms


def deadline_of(settings: Settings, request: PlanRequest, arrival: float) -> float:
    """When the plan of a request arriving at ``arrival`` must be done."""
    return arrival + (time_limit_ms(settings, request) or settings.max_time_limit_ms) / 1000.0


def check_limits(settings: Settings, request: PlanRequest) -> None:
    """The size limits (TooLarge) and solver bounds (InvalidRequest) of a request: cheap,
    so the service checks them before the request takes a place in the queue."""
    s, o = settings, request.solver
    too_large = [
        ("cargo", len(request.cargo), s.max_cargo),
        ("warehouse.nodes", len(request.warehouse.nodes) if request.warehouse else 0, s.max_nodes),
        ("warehouse.edges", len(request.warehouse.edges) if request.warehouse else 0, s.max_edges),
        ("agvs", len(request.agvs) if request.agvs else 0, s.max_agvs),
    ]
    for field, count, limit in too_large:
        if count > limit:
            raise TooLarge("too_large", f"{count} items, the limit is {limit}", field)
    bounds = [
        ("solver.time_limit_ms", o.time_limit_ms, s.max_time_limit_ms),
        ("solver.iterations", o.iterations, s.max_iterations),
        ("solver.ants", o.ants, s.max_ants),
    ]
    for field, value, limit in bounds:
        if value is not None and value > limit:
            raise InvalidRequest("out_of_range", f"{value} exceeds the limit {limit}", field)


def check_estimate(settings: Settings, request: PlanRequest) -> Estimate:
    """What the plan would cost (:mod:`service.planning.estimate`), refused at once when
    over a limit: memory (TooLarge) or a time limit its matrices alone would outlast
    (InvalidRequest). A limit a little short still plans (the greedy tour, with a
    warning): the slack is issue 12's 20 ms."""
    e = estimate(request)
    if e.memory_mb > settings.max_plan_memory_mb:
        raise TooLarge(
            "plan_too_large", f"the plan would need about {e.memory_mb:.0f} MB ({e.places} places over "
            f"{e.nodes} graph nodes), over the limit of {settings.max_plan_memory_mb:.0f} MB "
            "(NAHACO_MAX_PLAN_MEMORY_MB)", "cargo",
        )
    limit_ms = time_limit_ms(settings, request)
    if limit_ms is not None and 1000 * e.matrix_seconds > limit_ms + 20:
        raise InvalidRequest(
            "time_limit_too_short", f"building the stop-to-stop costs alone takes about "
            f"{1000 * e.matrix_seconds:.0f} ms ({e.places} places over {e.nodes} graph nodes), over the time "
            f"limit of {limit_ms} ms by {1000 * e.matrix_seconds - limit_ms:.0f} ms", "solver.time_limit_ms",
        )
    return e


def _stopped_by(result: Result | None, iterations: int | None, criteria: MultipleCriteria,
                done: int | None = None) -> StoppedBy:
    if result is not None and result.exact:
        return "exact"
    if any(isinstance(c, Cancelled) and c.event.is_set() for c in criteria.criteria):
        return "cancelled"
    done = result.iterations if result is not None else done
    if iterations is not None and done >= iterations:
        return "iterations"
    if any(isinstance(c, (NoImprovement, Coolings)) and c.converged for c in criteria.criteria):
        return "converged"
    return "time_limit"


__all__ = ["DEPOT", "Planner"]
