"""Whole trips moved between routes by the exact congestion between routes
(:mod:`service.aco.trips`): a route does not congest itself, so trips that share a lift
belong on one route; no move makes a plan costlier or infeasible."""

from __future__ import annotations

from collections import deque

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from service.aco.routes import make_data
from service.aco.trips import LegPaths, TripDescent
from tests.aco.test_orders import _feasible


def _paths(n_nodes: int, edges: list[tuple[int, int]], place_node: list[int], w: np.ndarray, k: int) -> LegPaths:
    """Each edge a chain driven both ways (arcs 2e and 2e + 1); each place's tree by
    breadth-first search from its node."""
    tail = np.array([x for a, b in edges for x in (a, b)], np.int64)
    head = np.array([x for a, b in edges for x in (b, a)], np.int64)
    out = [[] for _ in range(n_nodes)]
    for arc, t in enumerate(tail):
        out[t].append(arc)
    pred = np.full((len(place_node), n_nodes), -1, np.int32)
    for i, src in enumerate(place_node):
        seen, queue = {src}, deque([src])
        while queue:
            v = queue.popleft()
            for arc in out[v]:
                if head[arc] not in seen:
                    seen.add(int(head[arc]))
                    pred[i, head[arc]] = arc
                    queue.append(int(head[arc]))
    return LegPaths(pred=pred, tail=tail, chain=(np.arange(2 * len(edges)) // 2).astype(np.int32),
                    nodes=np.asarray(place_node, np.int64), w=np.asarray(w, np.float64), fixed=np.zeros((k, len(edges))))


def _chains(p: LegPaths, i: int, j: int) -> list[int]:
    out, v = [], p.nodes[j]
    while v != p.nodes[i]:
        a = p.pred[i, v]
        out.append(int(p.chain[a]))
        v = p.tail[a]
    return out


def _objective(data, p: LegPaths, routes) -> tuple[float, float]:
    """(static + induced, induced) recomputed: legs' costs, and sum_e w_e (F_e^2 - sum_r f_re^2)."""
    m = data.cost.shape[0]
    static, flows = 0.0, []
    for r, route in enumerate(routes):
        f = np.zeros(len(p.w))
        if route:
            places = [int(data.loc[m + 2 * r]), *route, int(data.loc[m + 2 * r + 1])]
            for a, b in zip(places[:-1], places[1:]):
                static += data.cost[a, b]
                for e in _chains(p, a, b):
                    f[e] += 1
        flows.append(f)
    flows = np.array(flows)
    total = flows.sum(axis=0)
    induced = float(p.w @ (total ** 2 - (flows ** 2).sum(axis=0)))
    return static + induced, induced


def _two_lifts():
    """A dock (node 0) under two lifts (edges 0-1 and 0-2); four pallets, two above each
    lift, each to the dock; one pallet on board at a time. Places: 0 the dock, then
    (pick, drop) per pallet."""
    place_node = [0, 1, 0, 1, 0, 2, 0, 2, 0]
    hops = np.array([[0, 1, 1], [1, 0, 2], [1, 2, 0]], float)
    dist = hops[np.ix_(place_node, place_node)]
    demand = np.zeros((9, 3))
    drop_of = np.full(9, -1, np.int32)
    for p in (1, 3, 5, 7):
        drop_of[p] = p + 1
        demand[p], demand[p + 1] = (1, 0, 1), (-1, 0, -1)
    data = make_data(dist, dist, demand, np.r_[0.0, np.ones(8)], np.zeros(2, np.int32), np.zeros(2, np.int32),
                     np.tile([np.inf, np.inf, 1.0], (2, 1)), np.full(2, np.inf), drop_of=drop_of)
    return data, _paths(3, [(0, 1), (0, 2)], place_node, np.array([1.0, 1.0]), 2)


def test_trips_up_one_lift_gather_on_one_route():
    """Each AGV fetching one pallet over each lift: every lift's two routes congest each
    other (4^2 - 2^2 - 2^2 = 8 a lift); the same trips with each lift on one route
    cost the same legs and congest nothing."""
    data, paths = _two_lifts()
    mixed = [[1, 2, 5, 6], [3, 4, 7, 8]]
    before, induced = _objective(data, paths, mixed)
    assert induced == 16.0
    routes, moves = TripDescent(data, paths)(mixed)
    after, induced = _objective(data, paths, routes)
    assert moves >= 1 and induced == 0.0
    assert after == before - 16.0
    for route in routes:  # each route's trips over one lift (or none)
        assert len({paths.nodes[x] for x in route} - {0}) <= 1
    assert sorted(x for route in routes for x in route) == list(range(1, 9))


def test_trips_trade_places_where_a_shift_has_no_room_for_more():
    """The same with shifts that fit two trips (2 time units each) but not three: no trip
    can join the other route, two can trade places."""
    data, paths = _two_lifts()
    m = data.cost.shape[0]
    timed = make_data(data.dist[:m, :m], data.dist[:m, :m], data.demand, data.priority, np.zeros(2, np.int32),
                      np.zeros(2, np.int32), data.v_cap, data.v_maxdist, drop_of=data.dlv, time=data.dist[:m, :m],
                      v_shift=np.array([[0.0, 5.0], [0.0, 5.0]]))
    routes, _ = TripDescent(timed, paths)([[1, 2, 5, 6], [3, 4, 7, 8]])
    assert _feasible(timed, routes)
    assert [len(route) for route in routes] == [4, 4]
    assert _objective(timed, paths, routes)[1] == 0.0


def test_orders_of_mixed_trips_trade_places():
    """Two pallets a trip, each AGV's one trip over both lifts (4 time units) in a shift of
    5: no trip can join the other's, two orders trading places put each lift on one route
    (and save the drive between them)."""
    data, paths = _two_lifts()
    pairs = make_data(data.dist[:9, :9], data.dist[:9, :9], data.demand, data.priority, np.zeros(2, np.int32),
                      np.zeros(2, np.int32), np.tile([np.inf, np.inf, 2.0], (2, 1)), data.v_maxdist, drop_of=data.dlv,
                      time=data.dist[:9, :9], v_shift=np.array([[0.0, 5.0], [0.0, 5.0]]))
    mixed = [[1, 5, 2, 6], [3, 7, 4, 8]]  # A1 (lift 1), B1 (lift 2), their drops; A2, B2
    assert _objective(pairs, paths, mixed) == (24.0, 16.0)
    routes, moves = TripDescent(pairs, paths)(mixed)
    assert moves == 1
    assert _objective(pairs, paths, routes) == (4.0, 0.0)
    assert _feasible(pairs, routes)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), timed=st.booleans())
def test_no_move_makes_a_plan_costlier_or_infeasible(seed, timed):
    """Property: random orders on a random graph, from a random feasible plan: the plan
    after the descent is feasible, serves the same customers, and its exact cost (legs
    plus induced congestion, recomputed) is no higher."""
    rng = np.random.default_rng(seed)
    n_nodes, orders, k = 12, 8, 3
    edges = [(v, int(rng.integers(v))) for v in range(1, n_nodes)]  # a random tree ...
    edges += [(int(a), int(b)) for a, b in rng.integers(n_nodes, size=(4, 2)) if a != b]  # ... and a few more
    place_node = [0] + rng.integers(n_nodes, size=2 * orders).tolist()
    paths = _paths(n_nodes, edges, place_node, rng.uniform(0.1, 2.0, len(edges)), k)
    m = len(place_node)
    hops = np.array([[len(_chains(paths, i, j)) for j in range(m)] for i in range(m)], float)
    cost = hops * rng.uniform(1.0, 1.5, (m, m))
    demand = np.zeros((m, 3))
    drop_of = np.full(m, -1, np.int32)
    for o in range(orders):
        p = 1 + 2 * o
        drop_of[p] = p + 1
        size = float(rng.integers(1, 3))
        demand[p], demand[p + 1] = (size, 0, 1), (-size, 0, -1)
    extra = {}
    if timed:
        extra = dict(time=hops, v_shift=np.tile([0.0, float(rng.uniform(15, 60))], (k, 1)))
    data = make_data(cost, hops, demand, np.r_[0.0, np.ones(m - 1)], np.zeros(k, np.int32), np.zeros(k, np.int32),
                     np.tile([3.0, np.inf, np.inf], (k, 1)), np.full(k, np.inf), drop_of=drop_of, **extra)
    plan = [[] for _ in range(k)]
    for o in rng.permutation(orders):  # one trip per order, each on a random route
        plan[int(rng.integers(k))] += [1 + 2 * int(o), 2 + 2 * int(o)]
    if not _feasible(data, plan):
        return
    descend = TripDescent(data, paths)
    routes, _ = descend(plan)
    assert descend(plan)[0] == routes  # its buffers are left as it found them, for the next phase
    assert _feasible(data, routes)
    assert sorted(x for r in routes for x in r) == list(range(1, m))
    assert _objective(data, paths, routes)[0] <= _objective(data, paths, plan)[0] + 1e-9
