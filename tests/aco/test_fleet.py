"""The fleet engine on its own: optimal on tiny instances, exact route sums."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from service.aco import MaxIterations
from service.aco.fleet import FleetParams, _customer_lists, solve_fleet
from service.aco.route_search import _heap_pop, _heapify, construct, insert_unserved, local_search, ruin_recreate
from service.aco.routes import copy_sol, get_routes, make_data, new_scratch, new_sol, plan_cost, recount, set_routes, take
from service.domain.cost import expert_heuristic
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.planning.fleet import fleet_data
from service.planning.report import PlannedRoute, report
from tests.aco.chains import chain_on_links_and_arrays


def _cvrp(seed: int, n: int = 7, asymmetric: bool = False, k: int = 3, capacity: float = 10.0):
    rng = np.random.default_rng(seed)
    xy = rng.random((n + 1, 2)) * 10
    cost = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    if asymmetric:
        cost = cost * (1 + rng.random(cost.shape))
    demand = np.zeros((n + 1, 3))
    demand[1:, 0] = rng.integers(1, 6, n)
    demand[1:, 2] = 1
    priority = np.r_[0.0, np.ones(n)]
    cap = np.full((k, 3), np.inf)
    cap[:, 0] = capacity
    data = make_data(cost, cost, demand, priority, np.zeros(k, np.int32), np.zeros(k, np.int32), cap, np.full(k, np.inf))
    return data, cost, demand


def _brute_force(cost, demand, capacity=10, vehicles=3):
    """Every order of the customers cut into at most ``vehicles`` routes."""
    n = len(cost) - 1
    c = cost.tolist()
    w = demand[:, 0].tolist()
    best = np.inf
    for perm in itertools.permutations(range(1, n + 1)):
        for cuts in itertools.combinations_with_replacement(range(n + 1), vehicles - 1):
            bounds = (0, *cuts, n)
            total = 0.0
            for a, b in zip(bounds[:-1], bounds[1:]):
                part = perm[a:b]
                if not part:
                    continue
                if sum(w[x] for x in part) > capacity:
                    total = np.inf
                    break
                total += c[0][part[0]] + sum(c[x][y] for x, y in zip(part[:-1], part[1:])) + c[part[-1]][0]
            best = min(best, total)
    return best


@pytest.mark.parametrize("resume_from_best", [False, True])
@pytest.mark.parametrize("asymmetric", [False, True])
@pytest.mark.parametrize("seed", [1, 2])
def test_optimal_on_tiny_cvrp(seed, asymmetric, resume_from_best):
    """Seven customers, three vehicles of capacity 10: the brute-force optimum."""
    data, cost, demand = _cvrp(seed, asymmetric=asymmetric)
    params = FleetParams(chain=200, resume_from_best=resume_from_best)
    res = solve_fleet(data, expert_heuristic(cost + np.eye(len(cost))), params, MaxIterations(20), seed=1)
    assert res.cost == pytest.approx(_brute_force(cost, demand), rel=1e-9)
    assert not res.unserved
    assert 0 < res.annealing < res.runtime  # what a planner's phases weigh their overhead by
    for stops in res.routes:
        assert demand[stops, 0].sum() <= 10


def test_unserved_when_the_fleet_is_full():
    """Total demand beyond the fleet's: some customers stay unserved, the rest fit."""
    data, cost, demand = _cvrp(3, n=12)
    data = data._replace(v_cap=np.array([[8.0, np.inf, np.inf]] * 3))
    res = solve_fleet(data, expert_heuristic(cost + np.eye(len(cost))), FleetParams(chain=100), MaxIterations(5))
    served = [x for r in res.routes for x in r]
    assert res.unserved and sorted(served + res.unserved) == list(range(1, 13))
    assert all(demand[r, 0].sum() <= 8 for r in res.routes)


@pytest.fixture(scope="module")
def congested():
    body = fleet_request(50, 5, seed=4, levels=3, aisles=6, slots=12)
    req = PlanRequest.model_validate(body)
    problem = build_problem(req)
    data, _ = fleet_data(problem, req)
    return req, problem, data


def test_the_recreate_heap_yields_by_increasing_key_and_keeps_the_set():
    rng = np.random.default_rng(3)
    keys = rng.random(57)
    items = np.arange(57, dtype=np.int32)
    want = np.argsort(keys)
    _heapify(keys, items, 57)
    got = [_heap_pop(keys, items, 57 - q) for q in range(57)]
    assert got == want.tolist()
    assert sorted(items.tolist()) == list(range(57))  # every item still there for the undo


@pytest.mark.parametrize("seed", [11, 12])
def test_a_full_fleet_recreates_until_nothing_fits(seed):
    """A fleet that cannot carry its wave (80 customers, 3 vehicles of 10: about a sixth
    fit). Such a step's recreate draws its order from a heap and ends once no route has
    room for any customer left. The chain keeps capacities and its sums, and no customer
    it leaves unserved fits any route."""
    n, k = 80, 3
    data, cost, demand = _cvrp(seed, n, k=k)
    custs = np.arange(1, n + 1, dtype=np.int32)
    adj = custs[np.argsort(cost[:, 1:], axis=1, kind="stable")].astype(np.int32)
    s, best, check = new_sol(data, by_position=True), new_sol(data), new_sol(data)
    x = new_scratch(data)
    ruin_recreate(data, s, best, x, adj, custs, 400, 3.0, 0.3, 6.0, 6, 0.01, seed, 0.5, 0.01)
    for sol in (s, best):
        assert (sol.load <= data.v_cap + 1e-9).all()
        copy_sol(sol, check)
        recount(data, check)
        for name in ("rcost", "load", "rlen", "obj"):
            assert np.allclose(getattr(sol, name), getattr(check, name), rtol=1e-12), name
        unserved = [z for z in custs if sol.route[z] < 0]
        assert len(unserved) >= n - 30 and sol.obj[0] == len(unserved)
        room = (data.v_cap[:, 0] - sol.load[:, 0]).max()
        assert all(demand[z, 0] > room for z in unserved)


@pytest.mark.parametrize("seed", [5, 6])
def test_the_greedy_recreate_puts_back_the_cheapest_insertion_of_all_again_and_again(seed):
    """_greedy_recreate against the greedy written out on route lists: every pending
    customer priced at every position of every route with room (an empty one too), the
    cheapest inserted, again and again until none fits (asymmetric costs: no ties)."""
    from service.aco.route_search import _empty_routes, _greedy_recreate, _with_room

    n, k = 40, 4
    data, cost, demand = _cvrp(seed, n, asymmetric=True, k=k)
    s, x = new_sol(data, by_position=True), new_scratch(data)
    set_routes(data, s, [[1, 2], [3, 4, 5], [6], []])
    pending = np.array([z for z in range(1, n + 1) if s.route[z] < 0], np.int32)
    x.pending[: len(pending)] = pending
    nr = _with_room(data, s, x, x.pending, len(pending), _empty_routes(data, s, x))
    least = demand[pending, 0].min()
    assert sorted(x.perm[:nr].tolist()) == [r for r in range(k) if s.load[r, 0] + least <= 10]
    _greedy_recreate(data, s, x, x.pending, len(pending), nr, 0.0, 0)

    routes, left = [[1, 2], [3, 4, 5], [6], []], set(pending.tolist())
    while True:
        moves = [(cost[a, z] + cost[z, b] - cost[a, b], z, r, i)
                 for z in left for r, route in enumerate(routes)
                 if demand[route, 0].sum() + demand[z, 0] <= 10
                 for i, (a, b) in enumerate(zip([0, *route], [*route, 0]))]
        if not moves:
            break
        _, z, r, i = min(moves)
        routes[r].insert(i, z)
        left.remove(z)
    assert get_routes(data, s) == routes
    assert sorted(x.pending[: len(pending)].tolist()) == sorted(pending.tolist())  # the set stays for the undo


@pytest.mark.parametrize("split_rate", [0.0, 1.0], ids=["plain strings", "split strings"])
def test_kept_sums_match_a_recount_and_the_report(congested, split_rate):
    """After construction, local search and a ruin-and-recreate chain, the route sums kept
    move by move equal a recount from the links, and the plan's cost is the report's."""
    req, problem, data = congested
    custs = np.flatnonzero(data.priority > 0).astype(np.int32)
    eta_b = expert_heuristic(problem.cost) ** 2
    cand = _customer_lists(-eta_b, custs, 8)
    sym = data.cost + data.cost.T
    nbr = _customer_lists(sym, custs, 10)
    adj = custs[np.argsort(sym[:, custs], axis=1, kind="stable")].astype(np.int32)
    s, best, check = new_sol(data), new_sol(data), new_sol(data)
    x = new_scratch(data)
    construct(data, s, x, np.ones_like(eta_b), eta_b, cand, custs, 3)
    recount(data, s)
    assert local_search(data, s, x, nbr, custs, 20) > 0
    copy_sol(s, best)
    ruin_recreate(data, s, best, x, adj, custs, 300, 5.0, 0.5, 8.0, 6, 0.01, 5, split_rate, 0.01)
    assert (s.load <= data.v_cap + 1e-9).all() and s.obj[0] == best.obj[0] == 0.0
    blind = req.model_copy(update={"cost_model": req.cost_model.model_copy(update={"agv_traffic": 0.0})})
    for sol in (s, best):
        copy_sol(sol, check)
        recount(data, check)
        for name in ("rcost", "rdist", "load", "rlen", "obj"):
            assert np.allclose(getattr(sol, name), getattr(check, name), rtol=1e-12), name
        routes = [PlannedRoute(k, [0, *stops, 0]) for k, stops in enumerate(get_routes(data, sol))]
        _, totals = report(problem, blind, routes, [])
        assert totals.cost == pytest.approx(plan_cost(sol), rel=1e-9)


@pytest.mark.parametrize("limited", [False, True], ids=["no distance limit", "distance limits"])
def test_a_chain_on_route_arrays_searches_as_on_the_links(congested, limited):
    """The annealing's solution keeps its routes as arrays by position for the insertion
    scan: the same chain from the same seed takes the same steps as on the links alone,
    and the arrays it ends with are its routes."""
    req, problem, data = congested
    custs = np.flatnonzero(data.priority > 0).astype(np.int32)
    eta_b = expert_heuristic(problem.cost) ** 2
    cand = _customer_lists(-eta_b, custs, 8)
    start = new_sol(data)
    construct(data, start, new_scratch(data), np.ones_like(eta_b), eta_b, cand, custs, 3)
    recount(data, start)
    if limited:  # binding for some insertions, kept by the plan the chain starts from
        data = data._replace(v_maxdist=np.full(data.v_cap.shape[0], 1.05 * float(start.rdist.max())))
    (links, links_best, _), (arrays, arrays_best, _) = chain_on_links_and_arrays(data, start, 400, 8.0, 6)
    for a, b in ((links, arrays), (links_best, arrays_best)):
        assert (a.succ == b.succ).all() and plan_cost(a) == plan_cost(b)
    rebuilt = new_sol(data, by_position=True)
    take(data, links, rebuilt)  # the arrays from the links alone
    for r in range(data.v_cap.shape[0]):
        used = arrays.rlen[r] + 2
        assert (arrays.at[r, :used] == rebuilt.at[r, :used]).all()
        assert (arrays.at_loc[r, :used] == data.loc[arrays.at[r, :used]]).all()
        assert (arrays.arc[r, :used - 1] == rebuilt.arc[r, :used - 1]).all()


def test_local_search_never_worsens_and_keeps_capacity(congested):
    req, problem, data = congested
    custs = np.flatnonzero(data.priority > 0).astype(np.int32)
    eta_b = expert_heuristic(problem.cost)
    cand = _customer_lists(-eta_b, custs, 8)
    nbr = _customer_lists(data.cost + data.cost.T, custs, 10)
    x = new_scratch(data)
    for seed in range(3):
        s = new_sol(data)
        construct(data, s, x, np.ones_like(eta_b), eta_b, cand, custs, seed)
        recount(data, s)
        before = plan_cost(s)
        local_search(data, s, x, nbr, custs, 20)
        assert plan_cost(s) <= before + 1e-9
        assert (s.load <= data.v_cap + 1e-9).all()


class _CutShort:
    """A time limit that ends the search after its first round with 50 ms left, as
    MaxRuntime does when another round would overrun it; it counts the steps it hears of."""

    def __init__(self):
        self.steps, self.end = 0, None

    def __call__(self, best_cost: float) -> bool:
        self.end = time.perf_counter() + 0.05
        return True

    def cut_short(self) -> bool:
        return True

    def remaining(self) -> float:
        return self.end - time.perf_counter() if self.end is not None else 1.0

    def progress(self) -> float:
        return 0.5

    def add_work(self, steps: int) -> None:
        self.steps += steps


def test_the_rest_of_a_time_limit_cut_a_round_short_goes_to_the_annealing():
    """Where the time limit ends the search a round early, the annealing runs on for the
    rest of it (the chain grows with the steps that fit), and the plan stays feasible."""
    data, cost, demand = _cvrp(3, n=40)
    stop = _CutShort()
    res = solve_fleet(data, None, FleetParams(chain=200), stop, seed=1)
    assert res.iterations == 1 and stop.steps > 200  # the round's 200 steps and the rest
    for stops in res.routes:
        assert demand[stops, 0].sum() <= 10
    assert sorted([x for r in res.routes for x in r] + res.unserved) == list(range(1, 41))


def test_a_recreate_can_take_the_orders_nearest_its_ruin_first():
    """_recreate_keys' fifth order: by cost to and from the ruin's seed, both ways."""
    from service.aco.route_search import _recreate_keys

    data, cost, _ = _cvrp(4, n=12, asymmetric=True)
    pending = np.arange(1, 13, dtype=np.int32)
    keys = np.empty(12)
    _recreate_keys(data, pending, keys, 12, 4, 5)
    near = data.loc[pending]
    np.testing.assert_allclose(keys, cost[5, near] + cost[near, 5] - 1e12)  # priority 1: all alike
    assert np.argmin(keys) == 4  # the seed itself first


@pytest.mark.parametrize("seed, n_old, n_new, k, capacity", [
    (0, 8, 4, 3, 10.0), (1, 8, 4, 3, 10.0), (2, 8, 4, 3, 10.0),  # the greedy, some left for want of room
    (3, 1000, 150, 20, 200.0),  # too many positions to price again and again: one ranking
])
def test_a_warm_start_serves_its_new_customers_around_the_baseline(seed, n_old, n_new, k, capacity):
    """The baseline less its new customers gets them at their cheapest places, the
    baseline's stops kept in their routes and order, what is left fitting nowhere, and
    its sums those of a recount."""
    data, _, demand = _cvrp(seed, n_old + n_new, k=k, capacity=capacity)
    s = new_sol(data)
    baseline, load = [[] for _ in range(k)], np.zeros(k)
    for x in range(1, n_old + 1):
        r = int(np.argmin(load))
        if load[r] + demand[x, 0] <= capacity:
            baseline[r].append(x)
            load[r] += demand[x, 0]
    set_routes(data, s, baseline)
    placed = insert_unserved(data, s, new_scratch(data), np.arange(1, n_old + n_new + 1, dtype=np.int32))
    routes = get_routes(data, s)
    for before, after in zip(baseline, routes):
        assert [x for x in after if x in before] == before
    served = {x for r in routes for x in r}
    assert placed == len(served) - sum(map(len, baseline)) > 0
    for x in set(range(1, n_old + n_new + 1)) - served:  # left only where no route has the room
        assert all(demand[r, 0].sum() + demand[x, 0] > capacity for r in map(np.array, routes))
    check = new_sol(data)
    copy_sol(s, check)
    recount(data, check)
    assert np.allclose(s.rcost, check.rcost) and np.allclose(s.obj, check.obj)
