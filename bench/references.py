"""Reference solvers on a dense cost matrix: LKH-3 (elkai) and OR-Tools GLS.

Both need integer costs; the matrix is scaled so LKH's internal x100 precision stays
inside 32-bit integers, and every reported cost is recomputed on the float matrix.
"""

from __future__ import annotations

import time

import numpy as np


def _integer(cost: np.ndarray) -> np.ndarray:
    scale = 1e7 / max(float(cost.max()), 1e-12)
    return np.rint(cost * scale).astype(np.int64)


def tour_cost(tour: np.ndarray, cost: np.ndarray) -> float:
    tour = np.asarray(tour)
    return float(cost[tour, np.roll(tour, -1)].sum())


def lkh3(cost: np.ndarray, runs: int = 1) -> tuple[np.ndarray, float, float]:
    """LKH-3 via elkai: (tour, cost, seconds)."""
    import elkai

    m = _integer(cost)
    t = time.perf_counter()
    tour = elkai.DistanceMatrix(m.tolist()).solve_tsp(runs=runs)[:-1]
    seconds = time.perf_counter() - t
    return np.asarray(tour), tour_cost(np.asarray(tour), cost), seconds


def ortools_gls(cost: np.ndarray, seconds: float) -> tuple[np.ndarray, float, float]:
    """OR-Tools routing with guided local search for ``seconds``: (tour, cost, seconds)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    m = _integer(cost)
    n = len(m)
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(m.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(max(1, int(seconds * 1000)))
    t = time.perf_counter()
    sol = routing.SolveWithParameters(params)
    elapsed = time.perf_counter() - t
    idx, tour = routing.Start(0), []
    while not routing.IsEnd(idx):
        tour.append(manager.IndexToNode(idx))
        idx = sol.Value(routing.NextVar(idx))
    return np.asarray(tour), tour_cost(np.asarray(tour), cost), elapsed
