"""Contraction changes nothing a client can see: every figure of a plan is the same on
the contracted graph as on the original one, one-way aisles and parallel edges included."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.config import Settings
from service.domain.contraction import tree_sums
from service.domain.graph import dijkstra_places
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request, warehouse_request
from service.planning.planner import Planner
from service.planning.report import PlannedRoute, report
from tests.recompute import check_plan


def _with_parallel_edges(body: dict, every: int = 7) -> dict:
    """Copies of some edges beside them, shorter or longer, one-way or not."""
    body = copy.deepcopy(body)
    extra = []
    for k, e in enumerate(body["warehouse"]["edges"]):
        if k % every == 0:
            twin = dict(e, length=(k % 3) + 0.5, traffic=float(k % 5))
            if k % 2:
                twin["directed"] = True
            extra.append(twin)
    body["warehouse"]["edges"] += extra
    return body


CASES = {
    "one-way": warehouse_request(60, 3, levels=3, aisles=8, slots=20, one_way=True),
    "parallel": _with_parallel_edges(warehouse_request(60, 4, levels=2, aisles=8, slots=20)),
    "one-way+parallel": _with_parallel_edges(warehouse_request(50, 5, levels=2, aisles=6, slots=16, one_way=True)),
    "fleet": _with_parallel_edges(fleet_request(50, 4, 6, levels=3, aisles=6, slots=16)),
}


@pytest.mark.parametrize("name", CASES)
def test_every_figure_is_the_same_contracted_or_not(name):
    body = copy.deepcopy(CASES[name])
    body["solver"] = {"iterations": 3, "seed": 1}
    req = PlanRequest.model_validate(body)
    full, small = build_problem(req, contract_graph=False), build_problem(req)
    assert small.contracted.n_nodes < full.contracted.n_nodes / 2  # it did contract
    np.testing.assert_allclose(small.distance + small.congestion, full.distance + full.congestion, rtol=1e-12)
    plan = Planner(Settings(warmup=False)).plan(req).model_dump(by_alias=True)
    check_plan(body, plan)
    index = {c["id"]: k for k, c in enumerate(body["cargo"], start=1)}
    agv_index = {a["id"]: k for k, a in enumerate(body.get("agvs") or [])}

    def ends(agv) -> tuple[int, int]:
        if full.agv_start is None:
            return 0, 0
        return int(full.agv_start[agv_index[agv]]), int(full.agv_end[agv_index[agv]])

    routes = [PlannedRoute(r["agv"], [ends(r["agv"])[0], *(index[s] for s in r["stops"]), ends(r["agv"])[1]])
              for r in plan["routes"]]
    a, ta = report(full, req, routes, [])
    b, tb = report(small, req, routes, [])
    for key in ("distance", "congestion", "induced_congestion", "cost", "max_utilisation"):
        assert getattr(ta, key) == pytest.approx(getattr(tb, key), rel=1e-9)
    for ra, rb in zip(a, b):
        for la, lb in zip(ra.legs, rb.legs):
            for key in ("distance", "congestion", "induced_congestion", "handling", "cost"):
                assert getattr(la, key) == pytest.approx(getattr(lb, key), rel=1e-9, abs=1e-12)
            assert la.path[0] == lb.path[0] and la.path[-1] == lb.path[-1]


def _random_graph(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A strongly connected digraph in CSR order (a ring both ways plus random chords):
    (indptr, indices, tail)."""
    arcs = {(u, (u + 1) % n) for u in range(n)} | {((u + 1) % n, u) for u in range(n)}
    arcs |= {(int(u), int(v)) for u, v in rng.integers(0, n, (2 * n, 2)) if u != v}
    tail, head = np.array(sorted(arcs)).T
    indptr = np.searchsorted(tail, np.arange(n + 1))
    return indptr.astype(np.int64), head.astype(np.int64), tail.astype(np.int64)


def _path_from(rng: np.random.Generator, indptr, indices, s: int, steps: int) -> np.ndarray:
    out, v = [], s
    for _ in range(steps):
        a = int(rng.integers(indptr[v], indptr[v + 1]))
        out.append(a)
        v = int(indices[a])
    return np.array(out, np.int64)


@given(st.integers(0, 10_000), st.booleans())
@settings(max_examples=60, deadline=None)
def test_a_best_response_leg_is_a_cheapest_path_that_keeps_the_limits(seed, timed):
    """best_response_legs: a leg moves only onto a path cheaper than its own by more than eps
    under its weight, and then onto a cheapest one (scipy's Dijkstra agrees); the route
    stays within its length and, timed, inside its windows and shift."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from service.domain.contraction import best_response_legs, route_on_time

    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 25))
    indptr, indices, tail = _random_graph(rng, n)
    a = len(indices)
    length, congestion, priced = rng.uniform(0.1, 3, a), rng.uniform(0, 2, a), rng.uniform(0, 2, a) * (rng.random(a) < .5)
    super_time = length * rng.uniform(0.5, 1.5, a)
    n_legs = int(rng.integers(1, 6))
    legs, sources, targets, v = [], [], [], int(rng.integers(n))
    for _ in range(n_legs):
        leg = _path_from(rng, indptr, indices, v, int(rng.integers(1, 6)))
        sources.append(v)
        v = int(indices[leg[-1]])
        targets.append(v)
        legs.append(leg)
    divisor = rng.uniform(0.5, 2, n_legs)
    ptr = np.cumsum([0] + [len(leg) for leg in legs]).astype(np.int64)
    route_length = float(sum(length[leg].sum() for leg in legs))
    max_length = route_length + float(rng.uniform(-1, 3))
    times = np.array([super_time[leg].sum() for leg in legs])
    places = np.arange(n_legs + 1, dtype=np.int64)
    due = np.cumsum(times) + rng.uniform(-1, 2, n_legs)  # some windows are tight
    ready, service = np.zeros(n_legs + 1), np.zeros(n_legs + 1)
    due = np.concatenate([[0.0], due[:-1], [np.inf]])
    t_end = float(times.sum() + rng.uniform(0, 2))
    on_time_before = route_on_time(places, times, ready, due, service, 0.0, t_end, 1.0, 1e-9)

    new_ptr, new_arcs, changed, new_length = best_response_legs(
        indptr, indices, tail, length, congestion, priced, divisor, np.array(sources), np.array(targets),
        ptr, np.concatenate(legs), route_length, max_length, 1e-9, timed, super_time, times.copy(), places,
        ready, due, service, 0.0, t_end, 1.0)

    new_legs = np.split(new_arcs, new_ptr[1:-1])
    assert len(new_legs) == n_legs
    assert changed == any(not np.array_equal(x, y) for x, y in zip(new_legs, legs))
    np.testing.assert_allclose(new_length, sum(length[leg].sum() for leg in new_legs), rtol=1e-12)
    if changed:
        assert new_length <= max(max_length, route_length) + 1e-9
    if timed and changed and on_time_before:
        assert route_on_time(places, np.array([super_time[leg].sum() for leg in new_legs]), ready, due, service,
                        0.0, t_end, 1.0, 1e-9)
    for k, (old, new) in enumerate(zip(legs, new_legs)):
        assert tail[new[0]] == sources[k] and indices[new[-1]] == targets[k]
        assert np.array_equal(indices[new[:-1]], tail[new[1:]])  # a path, arc after arc
        if np.array_equal(old, new):
            continue
        w = length / divisor[k] + congestion + priced
        graph = csr_matrix((w, indices, indptr), shape=(n, n))
        cheapest = dijkstra(graph, indices=sources[k])[targets[k]]
        assert w[new].sum() == pytest.approx(cheapest, rel=1e-12)
        assert w[new].sum() < w[old].sum() - 1e-9


@pytest.mark.parametrize("name", sorted(CASES))
def test_sums_along_the_kept_trees_are_those_a_new_search_makes(name):
    """Figures summed along each place's stored tree are bit for bit what a search on the
    same weights sums."""
    problem = build_problem(PlanRequest.model_validate(CASES[name]))
    c, paths = problem.contracted, problem.paths
    value = np.random.default_rng(1).random(len(c.tail)) + c.congestion
    _, summed, _ = dijkstra_places(c.indptr, c.indices, c.weight, c.length, value, paths.nodes, paths.nodes)
    assert np.array_equal(tree_sums(paths.pred, c.tail, value, paths.nodes), summed)


def test_a_node_no_path_reaches_sums_to_inf():
    pred = np.array([[-1, 0, 1, -1]], np.int32)  # 0 -> 1 -> 2; 3 unreached
    out = tree_sums(pred, np.array([0, 1]), np.array([1.0, 2.0]), np.array([0, 1, 2, 3]))
    assert out.tolist() == [[0.0, 1.0, 3.0, np.inf]]


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_source_given_twice_gets_the_rows_of_its_own_search(name):
    """Cargo that share a node share its search: every row is what searching from its source
    alone gives, bit for bit."""
    problem = build_problem(PlanRequest.model_validate(CASES[name]))
    c, nodes = problem.contracted, problem.paths.nodes
    twice = np.concatenate([nodes[:5], nodes[:3], nodes[5:], nodes[2:4]])
    both = dijkstra_places(c.indptr, c.indices, c.weight, c.length, c.congestion, twice, nodes)
    for k in range(len(twice)):
        alone = dijkstra_places(c.indptr, c.indices, c.weight, c.length, c.congestion, twice[k:k + 1], nodes)
        for got, want in zip(both, alone):
            assert np.array_equal(got[k], want[0])
    value = c.congestion + 1.0  # and the sums along those trees, each tree summed once
    _, summed, pred = dijkstra_places(c.indptr, c.indices, c.weight, c.length, value, twice, twice)
    assert np.array_equal(tree_sums(pred, c.tail, value, twice), summed)
