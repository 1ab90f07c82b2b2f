"""Transport orders in the fleet engine (issue 22): every plan keeps each order's pick and
drop on one route, the pick first, the load on board within capacity at every moment and
every window; on instances small enough to enumerate, the search finds the optimum."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.aco import MaxIterations
from service.aco.fleet import FleetParams, solve_fleet
from service.aco.route_search import order_swaps
from service.aco.routes import get_routes, make_data, new_sol, plan_cost, set_routes
from tests.aco.chains import chain_on_links_and_arrays


def _instance(rng, orders: int, singles: int, k: int, cap: float, timed: bool, carried: int = 0):
    """Places: 0 the depot, then (pick, drop) per order, then single picks. The last
    ``carried`` orders ride on vehicle 0 from the start: their picks are not planned, their
    drops are pinned to it."""
    m = 1 + 2 * orders + singles
    xy = rng.uniform(0, 100, (m, 2))
    dist = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    demand = np.zeros((m, 3))
    drop_of = np.full(m, -1, np.int32)
    for o in range(orders):
        p, q = 1 + 2 * o, 2 + 2 * o
        drop_of[p] = q
        w = float(rng.integers(1, 8))
        demand[p], demand[q] = (w, 0, 1), (-w, 0, -1)
    demand[1 + 2 * orders:] = np.column_stack([rng.integers(1, 4, singles), np.zeros(singles), np.ones(singles)])
    priority = np.ones(m)
    priority[0] = 0
    cap_v = np.tile([cap, np.inf, np.inf], (k, 1))
    times = {}
    if timed:
        ready = np.full(m, -np.inf)
        due = np.full(m, np.inf)
        ready[1:] = rng.uniform(0, 300, m - 1)
        due[1:] = ready[1:] + rng.uniform(60, 250, m - 1)
        for o in range(orders):  # a drop's window can be met after its pick's
            p, q = 1 + 2 * o, 2 + 2 * o
            due[q] = max(due[q], due[p] + 5 + dist[p, q])
        times = dict(time=dist, ready=ready, due=due, service=np.where(np.arange(m) > 0, 5.0, 0.0),
                     v_shift=np.tile([0.0, 2000.0], (k, 1)))
    pin, load0 = np.full(m, -1, np.int32), np.zeros((k, 3))
    for o in range(orders - carried, orders):
        p, q = 1 + 2 * o, 2 + 2 * o
        drop_of[p], priority[p], pin[q] = -1, 0.0, 0
        load0[0] += demand[p]
    data = make_data(dist, dist, demand, priority, np.zeros(k, np.int32), np.zeros(k, np.int32), cap_v,
                     np.full(k, np.inf), drop_of=drop_of, pin=pin, v_load0=load0,
                     moving=np.arange(k) == 0 if carried else None, **times)
    return data


def _feasible(data, routes) -> bool:
    """Recomputed from the arrays: pairing, precedence, load on board, windows, shift."""
    m = data.cost.shape[0]
    for r, route in enumerate(routes):
        where = {x: i for i, x in enumerate(route)}
        load, t, prev = data.v_load0[r].copy(), data.ready[m + 2 * r], 0
        if any(data.pin[x] >= 0 and data.pin[x] != r for x in route):
            return False  # a drop of an order another vehicle carries
        for x in route:
            load += data.demand[x]
            if (load > data.v_cap[r] + 1e-9).any():
                return False
            if data.timed[0]:
                t = max(data.ready[x], t + data.svc[prev] + data.time[prev, x])
                if t > data.due[x] + 1e-9:
                    return False
            if data.dlv[x] >= 0 and where.get(int(data.dlv[x]), -1) <= where[x]:
                return False  # the drop elsewhere, or before its pick
            if data.pck[x] >= 0 and int(data.pck[x]) not in where:
                return False
            prev = x
        if data.timed[0] and route and t + data.svc[prev] + data.time[prev, 0] > data.due[m + 2 * r + 1] + 1e-9:
            return False
    return True


@pytest.mark.parametrize("timed", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_every_plan_keeps_orders_whole_in_order_within_capacity_and_windows(seed, timed):
    data = _instance(np.random.default_rng(seed), orders=14, singles=4, k=4, cap=12.0, timed=timed)
    result = solve_fleet(data, None, FleetParams(chain=300), MaxIterations(6), seed=seed, timed_chain=False)
    assert _feasible(data, result.routes)
    served = {x for route in result.routes for x in route}
    assert not served & set(result.unserved)
    assert len(served) + len(result.unserved) == data.cost.shape[0] - 1
    assert result.cost == pytest.approx(sum(
        sum(data.cost[a, b] for a, b in zip([0, *route], [*route, 0])) for route in result.routes if route))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), cap=st.sampled_from([8.0, 12.0, np.inf]), timed=st.booleans(),
       carried=st.integers(0, 1))
def test_capacity_holds_for_the_load_on_board_at_every_moment(seed, cap, timed, carried):
    """Property: whatever the instance, every route the search returns is feasible (an
    order on board from the start included)."""
    data = _instance(np.random.default_rng(seed), orders=6, singles=2, k=2, cap=cap, timed=timed, carried=carried)
    result = solve_fleet(data, None, FleetParams(chain=100, n_ants=2), MaxIterations(2), seed=seed,
                         timed_chain=False)
    assert _feasible(data, result.routes)


def _optimum(data) -> float:
    """One vehicle: the cheapest feasible sequence of all places, by enumeration."""
    m = data.cost.shape[0]
    best = np.inf
    for perm in itertools.permutations(range(1, m)):
        if _feasible(data, [list(perm)]):
            best = min(best, sum(data.cost[a, b] for a, b in zip((0, *perm), (*perm, 0))))
    return best


@pytest.mark.parametrize("seed", range(3))
def test_small_orders_are_planned_optimally(seed):
    """Three orders and one single pick on one AGV whose capacity lets at most two orders
    ride together: the search reaches the enumerated optimum."""
    data = _instance(np.random.default_rng(100 + seed), orders=3, singles=1, k=1, cap=10.0, timed=False)
    result = solve_fleet(data, None, FleetParams(chain=500), MaxIterations(5), seed=seed, timed_chain=False)
    assert not result.unserved
    assert result.cost == pytest.approx(_optimum(data))


def test_an_order_heavier_than_what_is_left_waits_for_a_drop():
    """Capacity 5, two orders of weight 5 on a line: the second pick can only come after the
    first drop, though picking both first would be shorter."""
    x = np.array([0.0, 1.0, 3.0, 2.0, 4.0])  # depot, pick A, drop A, pick B, drop B
    dist = np.abs(x[:, None] - x[None])
    demand = np.array([[0, 0, 0], [5, 0, 1], [-5, 0, -1], [5, 0, 1], [-5, 0, -1]], float)
    data = make_data(dist, dist, demand, np.array([0, 1, 1, 1, 1.0]), np.zeros(1, np.int32), np.zeros(1, np.int32),
                     np.array([[5.0, np.inf, np.inf]]), np.array([np.inf]),
                     drop_of=np.array([-1, 2, -1, 4, -1], np.int32))
    result = solve_fleet(data, None, FleetParams(chain=200), MaxIterations(3), seed=0, timed_chain=False)
    assert result.routes == [[1, 2, 3, 4]]


def _two_ends(weights: tuple[float, float], caps: tuple[float, float]):
    """Vehicle 0 at 0, vehicle 1 at 100 on a line; order A (picks 2 -> 3) at 95-98, order B
    (4 -> 5) at 5-2, each served by the far vehicle: 392 in all, 20 swapped."""
    x = np.array([0.0, 100.0, 95.0, 98.0, 5.0, 2.0])
    dist = np.abs(x[:, None] - x[None])
    (wa, wb) = weights
    demand = np.array([[0, 0, 0], [0, 0, 0], [wa, 0, 1], [-wa, 0, -1], [wb, 0, 1], [-wb, 0, -1]], float)
    data = make_data(dist, dist, demand, np.array([0, 0, 1, 1, 1, 1.0]), np.array([0, 1], np.int32),
                     np.array([0, 1], np.int32), np.array([[caps[0], np.inf, np.inf], [caps[1], np.inf, np.inf]]),
                     np.full(2, np.inf), drop_of=np.array([-1, -1, 3, -1, 5, -1], np.int32))
    s = new_sol(data)
    set_routes(data, s, [[2, 3], [4, 5]])
    custs = np.arange(2, 6, dtype=np.int32)
    return data, s, np.tile(custs, (6, 1)), custs


def test_two_orders_trade_routes_each_pick_and_drop_in_the_others_place():
    data, s, nbr, order = _two_ends((1.0, 1.0), (1.0, 1.0))
    assert plan_cost(s) == pytest.approx(392.0)
    assert order_swaps(data, s, nbr, order) == 1
    assert get_routes(data, s) == [[4, 5], [2, 3]]
    assert plan_cost(s) == pytest.approx(20.0)


def test_a_trade_that_would_overload_a_vehicle_is_refused():
    """Order A weighs 2 and vehicle 1 carries 1 at most: A stays on vehicle 0."""
    data, s, nbr, order = _two_ends((2.0, 1.0), (2.0, 1.0))
    assert order_swaps(data, s, nbr, order) == 0
    assert get_routes(data, s) == [[2, 3], [4, 5]]
    assert plan_cost(s) == pytest.approx(392.0)


@pytest.mark.parametrize("drop_of, demand_sign, message", [
    ([-1, 2, 1], -1, "not itself a pick"),
    ([-1, 2, -1], 1, "negated"),
])
def test_inconsistent_orders_are_refused(drop_of, demand_sign, message):
    demand = np.array([[0, 0, 0], [1, 0, 1], [demand_sign, 0, demand_sign]], float)
    with pytest.raises(ValueError, match=message):
        make_data(np.zeros((3, 3)), np.zeros((3, 3)), demand, np.array([0, 1, 1.0]), np.zeros(1, np.int32),
                  np.zeros(1, np.int32), np.full((1, 3), np.inf), np.array([np.inf]),
                  drop_of=np.array(drop_of, np.int32))


def test_an_order_on_board_is_dropped_by_its_vehicle_and_fills_it_until_then():
    """Vehicle 1 starts with 5 on board, dropped at place 1; a pick of 5 (place 2) fits
    its capacity of 6 only after that drop, and vehicle 0 may not make it."""
    x = np.array([0.0, 1.0, 2.0])
    dist = np.abs(x[:, None] - x[None])
    demand = np.array([[0, 0, 0], [-5, 0, -1], [5, 0, 1]], float)
    data = make_data(dist, dist, demand, np.array([0, 1, 1.0]), np.zeros(2, np.int32), np.zeros(2, np.int32),
                     np.array([[6.0, np.inf, np.inf]] * 2), np.full(2, np.inf), moving=np.array([False, True]),
                     pin=np.array([-1, 1, -1], np.int32), v_load0=np.array([[0, 0, 0], [5.0, 0, 1]]))
    result = solve_fleet(data, None, FleetParams(chain=200), MaxIterations(3), seed=0, timed_chain=False)
    assert 1 in result.routes[1] and 1 not in result.routes[0]
    route = result.routes[1]
    if 2 in route:
        assert route.index(2) > route.index(1), "the pick waits for the drop"


@pytest.mark.parametrize(("orders", "singles", "timed", "carried"), [
    (0, 40, True, 0), (12, 10, False, 0), (12, 10, True, 2),
], ids=["windows", "orders", "orders with windows, two on board"])
def test_a_chain_on_route_arrays_searches_as_on_the_links(orders, singles, timed, carried):
    """The annealing's insertion scan reads its solution's routes as arrays by position,
    windows, orders on board and all: the same chain from the same seed takes the same
    steps as on the links alone."""
    data = _instance(np.random.default_rng(5), orders, singles, 4, 14.0, timed, carried)
    # One ant's plan, no descent: a start the chain improves on.
    result = solve_fleet(data, None, FleetParams(chain=0, n_ants=1, local_search=False), MaxIterations(1), seed=1,
                         timed_chain=False)
    start = new_sol(data)
    set_routes(data, start, result.routes)
    (links, links_best, n_links), (arrays, arrays_best, n_arrays) = chain_on_links_and_arrays(data, start, 300, 6.0, 4)
    assert n_links == n_arrays > 0  # the chain found better plans, the same ones
    for a, b in ((links, arrays), (links_best, arrays_best)):
        assert (a.succ == b.succ).all() and plan_cost(a) == plan_cost(b)
