"""One plan: request -> matrices -> heuristic -> colony -> response."""

from __future__ import annotations

import logging
import time
import uuid
from typing import Literal, Protocol

import numpy as np

from service.aco import ColonyParams, MaxIterations, MaxRuntime, MultipleCriteria, Result, solve
from service.config import Settings
from service.domain import cost as cm
from service.domain.errors import InvalidRequest
from service.domain.problem import DEPOT, Problem, build_problem
from service.domain.schemas import (
    Leg,
    LegEdge,
    ModelRef,
    PlanRequest,
    PlanResponse,
    Route,
    SolverReport,
    Totals,
)

log = logging.getLogger("service.planner")

# Share of the time limit the colony may use; the rest pays for the report.
_SOLVE_SHARE = 0.97


class NeuralHeuristic(Protocol):
    """What the planner needs of a learned heuristic (see service.store)."""

    ref: ModelRef
    beta: float  # exponent of the heuristic in Eq. 2

    def heuristic(self, problem: Problem) -> np.ndarray:
        """(n, n) heuristic for the colony; legs off the candidate graph near zero."""
        ...


class ModelSource(Protocol):
    def get(self, version: int | None) -> NeuralHeuristic:
        """The model to plan with; raises InvalidRequest for an unknown version."""
        ...


class Planner:
    """Turns validated requests into plans. Thread-safe: it holds no per-plan state."""

    def __init__(self, settings: Settings, models: ModelSource | None = None):
        self.settings = settings
        self.models = models

    def plan(self, request: PlanRequest) -> PlanResponse:
        """Plan one request; the clock of its time limit starts here.

        Raises
        ------
        InvalidRequest
            For anything in the request that cannot be planned, naming the field.
        """
        start = time.perf_counter()
        self._check_limits(request)
        opts = request.solver
        seed = opts.seed if opts.seed is not None else int(np.random.default_rng().integers(2**32))
        limit_ms = opts.time_limit_ms
        if limit_ms is None and opts.iterations is None:
            limit_ms = self.settings.default_time_limit_ms
        # Resolve the model before the clock-heavy work, so a bad version fails fast.
        model = None
        if opts.heuristic == "neural":
            if self.models is None:
                raise InvalidRequest(
                    "no_model", "no model is loaded: use heuristic 'expert'", "solver.heuristic", 503
                )
            model = self.models.get(opts.model_version)

        problem = build_problem(request)
        eta = model.heuristic(problem) if model is not None else cm.expert_heuristic(problem.cost)
        params = self._params(request, problem.n, model.beta if model is not None else None)
        budget = (limit_ms or self.settings.max_time_limit_ms) / 1000.0
        criteria = [MaxRuntime(budget * _SOLVE_SHARE, start=start)]
        if opts.iterations is not None:
            criteria.append(MaxIterations(opts.iterations))
        result = solve(problem.cost, eta, params, MultipleCriteria(criteria), seed=seed)

        route = _route(problem, result.tour)
        elapsed = (time.perf_counter() - start) * 1000.0
        response = PlanResponse(
            plan_id=uuid.uuid4().hex,
            model=model.ref if model is not None else None,
            routes=[route],
            totals=Totals(distance=route.distance, congestion=route.congestion, cost=route.cost),
            solver=SolverReport(
                heuristic=opts.heuristic,
                iterations=result.iterations,
                elapsed_ms=round(elapsed, 3),
                ants=params.n_ants,
                seed=seed,
                local_search=params.local_search,
                time_limit_ms=limit_ms,
                stopped_by=_stopped_by(result, opts.iterations),
            ),
        )
        log.info("planned %d stops in %.1f ms, cost %.4f", problem.n - 1, elapsed, result.cost)
        return response

    def _check_limits(self, request: PlanRequest) -> None:
        s, o = self.settings, request.solver
        too_large = [
            ("cargo", len(request.cargo), s.max_cargo),
            ("warehouse.nodes", len(request.warehouse.nodes) if request.warehouse else 0, s.max_nodes),
            ("warehouse.edges", len(request.warehouse.edges) if request.warehouse else 0, s.max_edges),
        ]
        for field, count, limit in too_large:
            if count > limit:
                raise InvalidRequest("too_large", f"{count} items, the limit is {limit}", field, 413)
        bounds = [
            ("solver.time_limit_ms", o.time_limit_ms, s.max_time_limit_ms),
            ("solver.iterations", o.iterations, s.max_iterations),
            ("solver.ants", o.ants, s.max_ants),
        ]
        for field, value, limit in bounds:
            if value is not None and value > limit:
                raise InvalidRequest("out_of_range", f"{value} exceeds the limit {limit}", field)

    def _params(self, request: PlanRequest, n: int, beta: float | None) -> ColonyParams:
        o = request.solver
        default_ants = ColonyParams.n_ants if o.local_search else max(16, min(64, n))
        return ColonyParams(
            n_ants=o.ants or default_ants,
            local_search=o.local_search,
            candidates=self.settings.candidates,
            beta=beta if beta is not None else ColonyParams.beta,
        )


def _stopped_by(result: Result, iterations: int | None) -> Literal["time_limit", "iterations", "exact"]:
    if result.exact:
        return "exact"
    return "iterations" if iterations is not None and result.iterations >= iterations else "time_limit"


def _route(problem: Problem, tour: np.ndarray) -> Route:
    """Expand a tour into legs with node paths and per-edge figures."""
    ids = problem.stop_ids
    legs = []
    for i, j in zip(tour.tolist(), np.roll(tour, -1).tolist()):
        nodes = problem.leg_nodes(i, j)
        path = edges = None
        if nodes is not None and problem.graph is not None:
            g = problem.graph
            path = [g.ids[v] for v in nodes]
            edges = []
            for u, v in zip(nodes[:-1], nodes[1:]):
                a = g.arc(u, v)
                edges.append(
                    LegEdge(
                        source=g.ids[u], target=g.ids[v], edge=int(g.arc_edge[a]),
                        length=float(g.arc_length[a]), free_flow_time=float(g.arc_time[a]),
                        congestion=float(g.arc_congestion[a]),
                    )
                )
        legs.append(
            Leg(
                from_=ids[i], to=ids[j], path=path, edges=edges,
                distance=float(problem.distance[i, j]), handling=float(problem.handling[i, j]),
                congestion=float(problem.congestion[i, j]), cost=float(problem.cost[i, j]),
            )
        )
    return Route(
        agv=0,
        stops=[ids[k] for k in tour.tolist() if k != 0],
        legs=legs,
        distance=float(sum(leg.distance for leg in legs)),
        congestion=float(sum(leg.congestion for leg in legs)),
        cost=float(sum(leg.cost for leg in legs)),
    )


__all__ = ["DEPOT", "Planner"]
