"""The route pool: the cheapest partition of its routes, on vehicles that can drive them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.aco import MaxIterations
from service.aco.fleet import FleetParams, solve_fleet
from service.aco import pool as pool_module
from service.aco.pool import RoutePool
from service.aco.routes import make_data, new_sol, plan_cost, set_routes


def _line(capacity: np.ndarray, n: int = 4):
    """Customers 1..n on a line away from the depot 0 at the origin, costs |x - y|."""
    x = np.r_[0.0, np.arange(1, n + 1, dtype=float)]
    cost = np.abs(x[:, None] - x[None])
    demand = np.zeros((n + 1, 3))
    demand[1:, 0] = 1.0
    k = len(capacity)
    cap = np.full((k, 3), np.inf)
    cap[:, 0] = capacity
    return make_data(cost, cost, demand, np.r_[0.0, np.ones(n)], np.zeros(k, np.int32), np.zeros(k, np.int32),
                     cap, np.full(k, np.inf))


def _pooled(data, *plans):
    pool = RoutePool(data)
    for plan in plans:
        _put_plan(pool, data, plan, 0.0)
    return pool


def _put_plan(pool, data, plan, excess: float) -> None:
    """A plan's routes into ``pool`` as if seen ``excess`` above the best plan then."""
    s = new_sol(data)
    set_routes(data, s, plan)
    pool.add_routes(s, plan, excess)


def _cost(data, plan) -> float:
    s = new_sol(data)
    set_routes(data, s, plan)
    return float(plan_cost(s))


def test_the_pool_recombines_three_plans_routes_into_a_cheaper_one():
    data = _line(np.array([2.0, 2.0, 2.0]), n=6)
    # A route out and back on the line costs twice its farthest stop. Each plan holds one
    # of the routes near | middle | far (4 + 8 + 12 = 24), none holds all three.
    a = [[1, 2], [3, 5], [4, 6]]  # 4 + 10 + 12 = 26
    b = [[1, 5], [3, 4], [2, 6]]  # 10 + 8 + 12 = 30
    c = [[5, 6], [1, 3], [2, 4]]  # 12 + 6 + 8 = 26
    pool = _pooled(data, a, b, c)
    plan = pool.best_plan(a, 1.0, within=np.inf)
    assert plan is not None
    assert sorted(map(sorted, plan)) == [[1, 2], [3, 4], [5, 6]]
    assert plan[0] == [1, 2]  # a vehicle whose route was chosen again keeps it
    assert _cost(data, plan) == pytest.approx(24.0)
    assert pool.best_plan(plan, 1.0, within=np.inf) is None  # nothing beats the incumbent


def test_routes_seen_far_above_the_best_plan_stay_out_of_the_model():
    data = _line(np.array([2.0, 2.0]))
    a, b = [[1, 3], [2, 4]], [[1, 2], [3, 4]]
    pool = RoutePool(data)
    for plan, excess in ((a, 0.0), (b, 0.5)):
        _put_plan(pool, data, plan, excess)
    assert pool.best_plan(a, 1.0, within=0.1) is None
    assert pool.best_plan(a, 1.0, within=0.6) is not None


def test_a_route_goes_only_to_a_vehicle_of_the_class_it_was_driven_by():
    # Vehicle 0 carries 3, vehicle 1 one: a three-stop route is the big vehicle's.
    data = _line(np.array([3.0, 1.0]))
    incumbent = [[1, 2, 3], [4]]  # 6 + 8
    pool = _pooled(data, incumbent, [[2, 3, 4], [1]])  # 8 + 2
    plan = pool.best_plan(incumbent, 1.0, within=np.inf)
    assert plan == [[2, 3, 4], [1]]
    # Two routes seen on the big vehicle alone (4 + 8) cannot both be chosen: the class has
    # one vehicle.
    pool = _pooled(data, incumbent, [[1, 2], [3]], [[3, 4], [1]])
    assert pool.best_plan(incumbent, 1.0, within=np.inf) is None


def test_a_full_pool_drops_the_routes_of_its_worst_plans_and_keeps_the_best(monkeypatch):
    monkeypatch.setattr(pool_module, "MAX_ROUTES", 4)
    data = _line(np.array([2.0, 2.0, 2.0]), n=6)
    pool = RoutePool(data)
    plans = ([[1, 5], [3, 4], [2, 6]], [[5, 6], [1, 3], [2, 4]], [[1, 2], [3, 5], [4, 6]])
    for excess, plan in zip((0.3, 0.2, 0.0), plans):
        _put_plan(pool, data, plan, excess)
    # Each time it was full the pool kept the half of lowest excess: the last plan's routes.
    assert len(pool) == 3 and max(pool.excess) == 0.0
    incumbent = plans[2]
    assert pool.best_plan(incumbent, 1.0, within=np.inf) is None  # found, and nothing beats it


def test_vehicles_that_are_not_alike_are_classes_of_their_own():
    data = _line(np.array([3.0, 1.0, 1.0]))
    pool = RoutePool(data)
    assert pool.cls[1] == pool.cls[2] != pool.cls[0]
    assert list(pool.size[pool.cls]) == [1, 2, 2]


def _random_cvrp(seed: int, n: int, k: int):
    rng = np.random.default_rng(seed)
    xy = rng.random((n + 1, 2)) * 100
    cost = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    demand = np.zeros((n + 1, 3))
    demand[1:, 0] = rng.integers(1, 10, n)
    cap = np.full((k, 3), np.inf)
    cap[:, 0] = np.ceil(demand[:, 0].sum() / (k - 1))
    return make_data(cost, cost, demand, np.r_[0.0, np.ones(n)], np.zeros(k, np.int32), np.zeros(k, np.int32),
                     cap, np.full(k, np.inf))


@settings(max_examples=6, deadline=None)
@given(st.integers(0, 10_000))
def test_a_search_with_the_pool_serves_everyone_once_and_is_the_same_on_any_machine(seed):
    """Bounded by iterations (chunks of fixed length, models to a bound on nodes), the same
    seed makes the same plan; it serves every customer once within capacity."""
    data = _random_cvrp(seed, 40, 6)
    params = FleetParams(route_pool=True, chain=1500)
    runs = [solve_fleet(data, None, params, MaxIterations(12), seed=seed, timed_chain=False) for _ in range(2)]
    assert runs[0].routes == runs[1].routes
    served = sorted(x for r in runs[0].routes for x in r)
    assert served == list(range(1, 41))
    load = [data.demand[r, 0].sum() for r in runs[0].routes]
    assert max(load) <= data.v_cap[0, 0]
    assert runs[0].cost == pytest.approx(_cost(data, runs[0].routes))
