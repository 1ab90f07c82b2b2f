"""Stable re-plans (issue 23): a change penalty holds stops to the baseline's AGV and order."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.aco.route_search import ruin_recreate
from service.aco.routes import copy_sol, get_routes, make_data, new_scratch, new_sol, plan_cost, plan_penalties, recount, set_routes
from service.config import Settings
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.planning.planner import Planner
from service.planning.underway import longest_increasing_run
from tests.recompute import check_plan


@pytest.fixture(scope="module")
def planner(tmp_path_factory) -> Planner:
    return Planner(Settings(model_store=tmp_path_factory.mktemp("store"), warmup=False))


def _plan(planner: Planner, body: dict) -> dict:
    return planner.plan(PlanRequest.model_validate(body)).model_dump(mode="json", by_alias=True)


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_the_searchs_change_cost_is_the_reports_count(data):
    """Whatever the routes, the change cost in the kernels is the penalty times the stops
    taken from another AGV or left unserved, plus half those out of their baseline order."""
    k = data.draw(st.integers(1, 3))
    n = data.draw(st.integers(1, 9))
    m = n + 1  # place 0: every vehicle's terminal
    base_v = np.array([-1] + data.draw(st.lists(st.integers(-1, k - 1), min_size=n, max_size=n)), np.int32)
    base_i = np.zeros(m, np.int32)
    for v in range(k):  # ranks along each baseline route, in a drawn order
        mine = [x for x in range(1, m) if base_v[x] == v]
        for rank, x in enumerate(data.draw(st.permutations(mine))):
            base_i[x] = rank
    owner = data.draw(st.lists(st.integers(-1, k - 1), min_size=n, max_size=n))  # -1: unserved
    routes = [data.draw(st.permutations([x for x in range(1, m) if owner[x - 1] == v])) for v in range(k)]
    cost = np.ones((m, m))
    fd = make_data(cost, cost, np.zeros((m, 3)), np.r_[0.0, np.ones(n)], np.zeros(k, np.int32),
                   np.zeros(k, np.int32), np.full((k, 3), np.inf), np.full(k, np.inf),
                   base_vehicle=base_v, base_rank=base_i, change_penalty=3.0)
    moved = sum(1 for v, r in enumerate(routes) for x in r if base_v[x] >= 0 and base_v[x] != v)
    moved += sum(1 for x in range(1, m) if owner[x - 1] < 0 and base_v[x] >= 0)
    reordered = sum(len(own) - longest_increasing_run(own)
                    for v, r in enumerate(routes) for own in [[int(base_i[x]) for x in r if base_v[x] == v]])
    assert plan_penalties(fd, routes) == pytest.approx(3.0 * (moved + 0.5 * reordered))


def test_longest_increasing_run():
    assert longest_increasing_run([]) == 0
    assert longest_increasing_run([0, 1, 2, 3]) == 4
    assert longest_increasing_run([1, 2, 3, 0]) == 3  # one stop moved to the end: one reordered
    assert longest_increasing_run([3, 0, 1, 2]) == 3
    assert longest_increasing_run([3, 2, 1, 0]) == 1


def _shuffled_baseline(plan: dict) -> dict:
    """The plan's routes with each route's stops reversed and two stops traded between the
    first two routes: a worse plan for the AGVs to be executing."""
    routes = [list(reversed(r["stops"])) for r in plan["routes"]]
    routes[0][0], routes[1][0] = routes[1][0], routes[0][0]
    return {"routes": [{"agv": r["agv"], "stops": s} for r, s in zip(plan["routes"], routes)]}


def test_a_change_penalty_holds_the_plan_to_its_baseline_and_prices_what_changed(planner):
    body = fleet_request(30, 3, seed=5, levels=2, aisles=4, slots=8, solver={"iterations": 3, "seed": 1})
    first = _plan(planner, body)
    assert len([r for r in first["routes"] if len(r["stops"]) >= 2]) >= 2
    baseline = _shuffled_baseline(first)
    free = _plan(planner, {**body, "baseline": baseline})
    held = {**body, "baseline": baseline, "cost_model": {**body.get("cost_model", {}), "change_penalty": 1e6}}
    plan = _plan(planner, held)
    check_plan(held, plan)
    c = plan["changes"]
    assert c["moved"] == 0 and c["reordered"] == 0 and c["penalty"] == 0.0
    assert c["kept"] == sum(len(r["stops"]) for r in baseline["routes"])
    assert {r["agv"]: r["stops"] for r in plan["routes"]} == {
        r["agv"]: r["stops"] for r in baseline["routes"] if r["stops"]}
    # Without the penalty the search leaves the worse baseline, and the counts say how.
    f = free["changes"]
    assert free["totals"]["cost"] < plan["totals"]["cost"] - 1e-9
    assert f["moved"] + f["reordered"] > 0 and f["penalty"] == 0.0
    # A small penalty is reported as priced: per stop moved, and half per stop reordered.
    some = {**held, "cost_model": {**held["cost_model"], "change_penalty": 0.5}}
    s = _plan(planner, some)["changes"]
    assert s["penalty"] == pytest.approx(0.5 * (s["moved"] + 0.5 * s["reordered"]))


def test_with_a_change_penalty_a_new_order_goes_in_without_moving_the_others(planner):
    body = fleet_request(24, 3, seed=4, levels=2, aisles=4, slots=8, solver={"iterations": 3, "seed": 2})
    first = _plan(planner, body)
    baseline = {"routes": [{"agv": r["agv"], "stops": r["stops"]} for r in first["routes"]]}
    new = {**body["cargo"][0], "id": "rush"}
    again = {**body, "cargo": [*body["cargo"], new], "baseline": baseline,
             "cost_model": {**body.get("cost_model", {}), "change_penalty": 1e6}}
    plan = _plan(planner, again)
    check_plan(again, plan)
    c = plan["changes"]
    assert c["new"] == 1 and c["moved"] == 0 and c["reordered"] == 0 and c["dropped"] == 0


def test_the_annealing_keeps_the_change_cost_it_would_recount():
    """After a ruin-and-recreate chain from a baseline, with customers left unserved (too
    little capacity), every route's kept cost and the unserved penalty equal a recount."""
    rng = np.random.default_rng(7)
    m, k = 31, 4
    pts = rng.random((m, 2))
    cost = np.abs(pts[:, None, :] - pts[None, :, :]).sum(2)
    demand = np.zeros((m, 3))
    demand[1:, 2] = 1.0
    base_v = np.r_[-1, rng.integers(-1, k, m - 1)].astype(np.int32)
    base_i = np.r_[0, rng.permutation(m - 1)].astype(np.int32)  # ranks need only be distinct per route
    fd = make_data(cost, cost, demand, np.r_[0.0, np.ones(m - 1)], np.zeros(k, np.int32), np.zeros(k, np.int32),
                   np.tile([np.inf, np.inf, 6.0], (k, 1)), np.full(k, np.inf),
                   base_vehicle=base_v, base_rank=base_i, change_penalty=0.7)
    initial = [[x for x in range(1, m) if base_v[x] == v][:6] for v in range(k)]
    s, best, check = new_sol(fd), new_sol(fd), new_sol(fd)
    set_routes(fd, s, initial)
    copy_sol(s, best)
    custs = np.arange(1, m, dtype=np.int32)
    adj = custs[np.argsort(cost[:, custs], axis=1)].astype(np.int32)
    ruin_recreate(fd, s, best, new_scratch(fd), adj, custs, 400, 2.0, 0.05, 5.0, 4, 0.01, 3, 0.0, 1.0)
    for sol in (s, best):
        copy_sol(sol, check)
        recount(fd, check)
        assert np.allclose(sol.rcost, check.rcost) and np.allclose(sol.obj, check.obj)
        assert plan_cost(sol) == pytest.approx(plan_cost(check))
        assert check.obj[1] > 0  # 30 customers, room for 24: some are left
        assert plan_penalties(fd, get_routes(fd, sol)) == pytest.approx(plan_cost(sol) - sum(
            check.cc[m + 2 * r + 1] for r in range(k)))


def test_a_replan_of_alike_agvs_keeps_each_route_on_its_agv(planner):
    """Without a change penalty the search may hand a route to any AGV alike; the answer
    gives each to the AGV whose baseline it shares most with, at the same cost."""
    body = fleet_request(40, 4, seed=6, levels=2, aisles=4, slots=8, solver={"iterations": 3, "seed": 1})
    first = _plan(planner, body)
    baseline = {"routes": [{"agv": r["agv"], "stops": r["stops"]} for r in first["routes"]]}
    again = {**body, "cargo": [*body["cargo"], {**body["cargo"][0], "id": "rush"}], "baseline": baseline,
             "solver": {"iterations": 3, "seed": 2}}
    plan = _plan(planner, again)
    check_plan(again, plan)
    assert plan["changes"]["moved"] <= 0.25 * plan["changes"]["kept"]
