"""The clock's inputs to the search: travel times between places, windows and shifts.

A leg takes what :func:`service.planning.clock.travel_time` says its path takes: the
free-flow times of its edges plus the congestion delay of the request's own traffic
(with a graph), the given duration plus the given congestion (a matrix), or distance /
speed. The delay the other planned routes add is an expected cost, not a schedule, so
hard windows are checked without it (DESIGN.md, "Time and transport orders"). Pure
arrays from the request and its problem: the report's clock recomputes the same times
from the plan.
"""

from __future__ import annotations

import numpy as np

from service.domain.contraction import tree_sums
from service.domain.problem import Problem
from service.domain.schemas import Agv, Cargo, PlanRequest


def travel_times(problem: Problem, request: PlanRequest) -> np.ndarray:
    """(P, P) travel time of each leg along the path the plan reports for it."""
    speed = request.cost_model.speed
    g, c, paths = problem.graph, problem.contracted, problem.paths
    if g is not None and c is not None and paths is not None:
        if np.allclose(g.arc_time, g.arc_length / speed, rtol=1e-12, atol=0.0):
            free_flow = problem.distance / speed
        else:  # edges with their own free-flow times: sum them along the same trees
            free_flow = tree_sums(paths.pred, c.tail, np.ascontiguousarray(super_arc_free_flow(problem)),
                                  paths.nodes)
        return free_flow + problem.congestion
    given = request.matrix.duration if request.matrix is not None else None
    if given is not None:
        times = np.zeros_like(problem.distance)
        n = len(given)
        times[:n, :n] = np.asarray(given, np.float64)
        np.fill_diagonal(times, 0.0)
        return times + problem.congestion
    return problem.distance / speed + problem.congestion


def super_arc_free_flow(problem: Problem) -> np.ndarray:
    """(A',) free-flow time of each super-arc of the contracted graph: its edges' sum."""
    g, c = problem.graph, problem.contracted
    return np.add.reduceat(g.arc_time[c.arcs], c.arc_ptr[:-1]) if len(c.arcs) else np.zeros(0)


def service_times(problem: Problem, request: PlanRequest) -> np.ndarray:
    """(P,) how long serving each place takes (terminals: 0)."""
    out = np.zeros(problem.n_places)
    default = request.cost_model.service_time
    out[1:problem.n] = [default if c.service_time is None else c.service_time for c in request.cargo]
    for k, c in _orders(problem, request):
        out[problem.drop_place[k]] = default if c.deliver_service_time is None else c.deliver_service_time
    return out


def windows(problem: Problem, request: PlanRequest) -> tuple[np.ndarray, np.ndarray]:
    """(P,) ready and (P,) due of each place's window (open where none is given; a drop's
    is its cargo's deliver_window)."""
    ready = np.full(problem.n_places, -np.inf)
    due = np.full(problem.n_places, np.inf)
    for k, c in enumerate(request.cargo, start=1):
        if c.window is not None:
            ready[k] = c.window.ready
            due[k] = np.inf if c.window.due is None else c.window.due
    for k, c in _orders(problem, request):
        if c.deliver_window is not None:
            w, q = c.deliver_window, problem.drop_place[k]
            ready[q], due[q] = w.ready, np.inf if w.due is None else w.due
    return ready, due


def _orders(problem: Problem, request: PlanRequest) -> list[tuple[int, Cargo]]:
    """(stop, cargo) of each transport order."""
    return [(k, c) for k, c in enumerate(request.cargo, start=1) if c.deliver_to is not None] \
        if problem.drop_place is not None else []


def shifts(request: PlanRequest) -> np.ndarray:
    """(K, 2) when each AGV's route starts (:func:`route_start`) and by when it must end
    (its shift's end; default none)."""
    assert request.agvs is not None
    return np.array([[route_start(a), np.inf if a.shift is None or a.shift.end is None else a.shift.end]
                     for a in request.agvs], dtype=np.float64).reshape(len(request.agvs), 2)


def paces(request: PlanRequest) -> np.ndarray:
    """(K,) each AGV's travel time per unit of the legs' times: 1 / its speed."""
    assert request.agvs is not None
    return np.array([1.0 / a.speed for a in request.agvs], dtype=np.float64)


def route_start(agv: Agv | None) -> float:
    """When an AGV's route starts: its shift's start or when it is available, the later
    (default 0)."""
    if agv is None:
        return 0.0
    return max(agv.shift.start if agv.shift is not None else 0.0, agv.available_at or 0.0)
