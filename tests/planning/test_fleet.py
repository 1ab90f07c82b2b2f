"""Fleet plans end to end: recomputed figures, capacities, unassigned reasons, terminals."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.aco.stop import MaxRuntime, MultipleCriteria, progress
from service.config import Settings
from service.domain.problem import build_problem
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.planning.planner import Planner, _Phase, report_seconds, reported_stops
from tests.conftest import tiny_request
from tests.recompute import check_plan


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(Settings(warmup=False))


def plan(planner: Planner, body: dict) -> dict:
    return planner.plan(PlanRequest.model_validate(body)).model_dump(by_alias=True)


def fleet_body(**solver) -> dict:
    body = tiny_request(**solver)
    body["agvs"] = [{"id": "A", "capacity": {"weight": 12}}, {"id": "B", "capacity": {"weight": 12, "items": 2}}]
    return body


def test_fleet_plan_recomputes(planner):
    """Two AGVs on the tiny warehouse: every figure, flows included, follows from the request."""
    body = fleet_body()
    resp = plan(planner, body)
    check_plan(body, resp)
    assert {r["agv"] for r in resp["routes"]} <= {"A", "B"} and not resp["unassigned"]


def test_congested_fleet_recomputes_and_routes_meet(planner):
    """A generated 3-level fleet with narrow lifts: routes congest each other, and every
    figure of it (traffic per edge, induced congestion, utilisation) recomputes."""
    body = fleet_request(60, 6, seed=3, levels=3, aisles=6, slots=12, solver={"time_limit_ms": 1500, "seed": 2})
    resp = plan(planner, body)
    check_plan(body, resp)
    assert resp["totals"]["induced_congestion"] > 0 and resp["totals"]["agvs_used"] >= 2


def test_one_way_fleet_recomputes(planner):
    body = fleet_request(40, 4, seed=5, levels=2, aisles=6, slots=12, one_way=True,
                         solver={"time_limit_ms": 800, "seed": 2})
    check_plan(body, plan(planner, body))


def test_agv_traffic_zero_costs_the_sum_of_single_agv_routes(planner):
    """kappa = 0: each route costs what it would cost alone (Eq. 9 on its legs' static costs)."""
    body = fleet_request(40, 4, seed=7, levels=3, aisles=6, slots=12, solver={"iterations": 5, "seed": 1})
    body["cost_model"] = {"agv_traffic": 0.0}
    resp = plan(planner, body)
    check_plan(body, resp)
    problem = build_problem(PlanRequest.model_validate(body))
    index = {c["id"]: k for k, c in enumerate(body["cargo"], start=1)}
    alone = 0.0
    for route in resp["routes"]:
        places = [0, *(index[s] for s in route["stops"]), 0]
        cost = sum(problem.cost[a, b] for a, b in zip(places[:-1], places[1:]))
        assert route["cost"] == pytest.approx(cost, rel=1e-12)
        alone += cost
    assert resp["totals"]["induced_congestion"] == 0.0
    assert resp["totals"]["cost"] == pytest.approx(alone, rel=1e-12)


def test_routes_spread_over_the_lifts_when_they_congest(planner):
    """With the congestion between routes priced, the plan causes less of it than the same
    search blind to it (agv_traffic 0), scored by the same formula."""
    body = fleet_request(80, 10, seed=11, levels=3, aisles=6, slots=12, solver={"iterations": 6, "seed": 3})
    aware = plan(planner, body)
    blind_body = copy.deepcopy(body)
    blind_body["cost_model"] = {"agv_traffic": 0.0}
    blind = plan(planner, blind_body)
    # Score the blind plan's routes with the congestion they cause each other.
    from service.planning.report import PlannedRoute, report

    req = PlanRequest.model_validate(body)
    problem = build_problem(req)
    index = {c["id"]: k for k, c in enumerate(body["cargo"], start=1)}
    routes = [PlannedRoute(r["agv"], [0, *(index[s] for s in r["stops"]), 0]) for r in blind["routes"]]
    _, scored = report(problem, req, routes, [])
    assert aware["totals"]["induced_congestion"] < scored.induced_congestion
    assert aware["totals"]["cost"] < scored.cost


def test_seed_and_iterations_reproduce_a_fleet_plan(planner):
    """Bounded by iterations, a seeded fleet plan is the same however fast the machine is."""
    body = fleet_request(40, 4, seed=2, levels=2, aisles=6, slots=12, solver={"iterations": 3, "seed": 9})
    a, b = plan(planner, body), plan(planner, body)
    assert a["routes"] == b["routes"]


def test_starts_and_ends_away_from_the_depot(planner):
    """An AGV starting and ending elsewhere: its legs say 'start' and 'end' and begin and
    finish at its nodes; another ends at the depot after starting elsewhere."""
    body = tiny_request()
    body["agvs"] = [{"id": "A", "start": "d", "end": "h", "capacity": {"items": 2}},
                    {"id": "B", "start": "g", "capacity": {"items": 2}}]
    body["agvs"][1]["end"] = "a"
    resp = plan(planner, body)
    check_plan(body, resp)
    ends = {r["agv"]: (r["legs"][0]["from"], r["legs"][-1]["to"]) for r in resp["routes"]}
    assert ends.get("A", ("start", "end")) == ("start", "end")
    assert ends.get("B", ("start", "depot")) == ("start", "depot")
    assert len(resp["routes"]) == 2  # two items each: both must move


def test_points_as_terminals_without_a_graph(planner):
    body = {"depot": {"x": 0, "y": 0}, "metric": "manhattan",
            "cargo": [{"id": i, "x": i % 5, "y": i // 5, "weight": 1} for i in range(1, 16)],
            "agvs": [{"id": "n", "start": {"x": 0, "y": 4}, "capacity": {"weight": 8}},
                     {"id": "s", "capacity": {"weight": 8}}],
            "solver": {"iterations": 5, "seed": 0}}
    resp = plan(planner, body)
    check_plan(body, resp)


def test_matrix_metric(planner):
    """A small CVRP given as a matrix (VROOM-style): capacities hold, figures recompute."""
    rng = np.random.default_rng(4)
    xy = rng.random((13, 2)) * 100
    dist = np.rint(np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))).tolist()
    body = {"metric": "matrix", "matrix": {"distance": dist, "congestion": (np.array(dist) * 0.1).tolist()},
            "cargo": [{"id": f"c{i}", "weight": int(w)} for i, w in enumerate(rng.integers(1, 9, 12), start=1)],
            "agvs": [{"id": k, "capacity": {"weight": 15}} for k in range(5)],
            "cost_model": {"alpha": 0, "beta": 0, "gamma": 1, "delta": 0}, "solver": {"iterations": 10, "seed": 1}}
    resp = plan(planner, body)
    check_plan(body, resp)
    assert resp["routes"][0]["legs"][0]["path"] is None and resp["totals"]["max_utilisation"] is None


# ------------------------------------------------------------------ unassigned


def test_exceeds_capacity(planner):
    body = fleet_body()
    body["cargo"][0]["weight"] = 50.0
    resp = plan(planner, body)
    check_plan(body, resp)
    assert [(u["id"], u["reason"]) for u in resp["unassigned"]] == [("p1", "exceeds_capacity")]


def test_unreachable(planner):
    body = fleet_body()
    body["warehouse"]["nodes"].append({"id": "island", "x": 9, "y": 9})
    body["cargo"].append({"id": "q", "node": "island"})
    resp = plan(planner, body)
    check_plan(body, resp)
    assert [(u["id"], u["reason"]) for u in resp["unassigned"]] == [("q", "unreachable")]


def test_an_agv_that_cannot_reach_a_cargo_never_serves_it(planner):
    """Two parts of a graph: B's start cannot reach A's cargo. Once A is full, what is left
    stays unassigned; B does not take it over a leg no path drives (that plan had a leg of
    cost 1e18, and its report looped on the missing path until memory ran out)."""
    body = {
        "warehouse": {"nodes": [{"id": f"n{i}", "x": i, "y": 5 * (i > 2), "z": 0} for i in range(5)],
                      "edges": [{"source": "n0", "target": "n1"}, {"source": "n1", "target": "n2"},
                                {"source": "n3", "target": "n4"}]},
        "depot": "n0", "cargo": [{"id": "c1", "node": "n1"}, {"id": "c2", "node": "n2"}],
        "agvs": [{"id": "A", "capacity": {"items": 1}}, {"id": "B", "start": "n3", "end": "n3"}],
        "solver": {"iterations": 5, "seed": 1},
    }
    resp = plan(planner, body)
    check_plan(body, resp)
    assert [r["agv"] for r in resp["routes"]] == ["A"]
    assert [u["reason"] for u in resp["unassigned"]] == ["fleet_capacity"]


def test_max_distance(planner):
    """p3 sits up the lift, 8 there and back; AGVs may drive 7 at most."""
    body = fleet_body()
    for agv in body["agvs"]:
        agv["max_distance"] = 7.0
    resp = plan(planner, body)
    check_plan(body, resp)
    reasons = {u["id"]: u["reason"] for u in resp["unassigned"]}
    assert reasons.get("p3") == "max_distance"
    assert all(r["distance"] <= 7.0 + 1e-9 for r in resp["routes"])


def test_the_report_reserve_counts_the_stops_the_fleet_can_carry():
    """The time kept for the report follows the stops it can list: an overloaded fleet of
    items capacities reports at most what its AGVs can still take (on board counted), and
    every stop where a capacity has no items or a cargo is a transport order."""
    body = fleet_request(40, 3, seed=2)
    for k, a in enumerate(body["agvs"]):
        a["capacity"]["items"] = 4
    body["agvs"][0]["on_board"] = [body["cargo"][0]["id"]]
    req = PlanRequest.model_validate(body)
    assert reported_stops(build_problem(req), req) == 4 + 4 + 3 + 1  # and the depot
    del body["agvs"][2]["capacity"]["items"]
    req = PlanRequest.model_validate(body)
    assert reported_stops(build_problem(req), req) == 41
    body["agvs"][2]["capacity"]["items"] = 4
    body["cargo"][5]["deliver_to"] = body["cargo"][6]["node"]
    req = PlanRequest.model_validate(body)
    assert reported_stops(build_problem(req), req) == build_problem(req).n


def test_fleet_capacity_leaves_the_lowest_priority_behind(planner):
    """Room for three of four cargo: the one with the lowest priority stays behind."""
    body = fleet_body(iterations=20)
    body["agvs"] = [{"id": "A", "capacity": {"items": 2}}, {"id": "B", "capacity": {"items": 1}}]
    for c, prio in zip(body["cargo"], (3, 1, 2, 5)):
        c["priority"] = prio
    resp = plan(planner, body)
    check_plan(body, resp)
    assert [(u["id"], u["reason"]) for u in resp["unassigned"]] == [("p2", "fleet_capacity")]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 10**6), agvs=st.integers(1, 4), cap=st.floats(5, 60))
def test_capacities_are_never_exceeded(planner, seed, agvs, cap):
    """Random weights and capacities: no route carries more than its AGV, each cargo once."""
    rng = np.random.default_rng(seed)
    body = {"depot": {"x": 0, "y": 0}, "metric": "euclidean",
            "cargo": [{"id": i, "x": float(x), "y": float(y), "weight": float(w), "size": float(z)}
                      for i, (x, y, w, z) in enumerate(rng.random((18, 4)) * [10, 10, 20, 3], start=1)],
            "agvs": [{"id": k, "capacity": {"weight": cap, "size": 6.0, "items": 5}} for k in range(agvs)],
            "solver": {"iterations": 3, "seed": seed % 1000}}
    check_plan(body, plan(planner, body))


# ------------------------------------------------------------------ bad fleet requests


@pytest.mark.parametrize(("name", "mutate", "code", "field"), [
    ("duplicate agv", lambda b: b["agvs"].append({"id": "A"}), "duplicate_agv", "agvs[2].id"),
    ("unknown start", lambda b: b["agvs"][0].update(start="nowhere"), "unknown_node", "agvs[0].start"),
    ("point start on a graph", lambda b: b["agvs"][1].update(end={"x": 0, "y": 0}), "terminal_not_node",
     "agvs[1].end"),
    ("negative capacity", lambda b: b["agvs"][0]["capacity"].update(weight=-1), "validation_error",
     "agvs[0].capacity.weight"),
    ("zero max distance", lambda b: b["agvs"][0].update(max_distance=0), "validation_error", "agvs[0].max_distance"),
    ("reserved cargo id", lambda b: b["cargo"][0].update(id="start"), "duplicate_cargo", "cargo[0].id"),
    ("zero priority", lambda b: b["cargo"][0].update(priority=0), "validation_error", "cargo[0].priority"),
    ("empty fleet", lambda b: b.update(agvs=[]), "validation_error", "agvs"),
])
def test_bad_fleet_requests_name_the_field(client, name, mutate, code, field):
    body = fleet_body()
    mutate(body)
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert (r.json()["error"]["code"], r.json()["error"]["field"]) == (code, field)


def _matrix_body() -> dict:
    return {"metric": "matrix", "matrix": {"distance": [[0, 2, 3], [2, 0, 4], [3, 4, 0]]},
            "cargo": [{"id": "a"}, {"id": "b"}]}


@pytest.mark.parametrize(("name", "mutate", "code", "field"), [
    ("short row", lambda b: b["matrix"]["distance"][1].pop(), "bad_matrix", "matrix.distance[1]"),
    ("missing row", lambda b: b["matrix"]["distance"].pop(), "bad_matrix", "matrix.distance"),
    ("negative entry", lambda b: b["matrix"]["distance"][0].__setitem__(1, -2), "validation_error",
     "matrix.distance[0][1]"),
    ("congestion shape", lambda b: b["matrix"].update(congestion=[[0]]), "bad_matrix", "matrix.congestion[0]"),
    ("depot with a matrix", lambda b: b.update(depot="d0"), "unexpected_field", "depot"),
    ("matrix without the metric", lambda b: b.update(metric="euclidean"), "unexpected_field", "matrix"),
    ("metric without a matrix", lambda b: b.pop("matrix"), "missing_matrix", "matrix"),
    ("terminal with a matrix", lambda b: b.update(agvs=[{"id": 1, "start": "x"}]), "unexpected_field",
     "agvs[0].start"),
])
def test_bad_matrix_requests_name_the_field(client, name, mutate, code, field):
    body = _matrix_body()
    mutate(body)
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert (r.json()["error"]["code"], r.json()["error"]["field"]) == (code, field)


def test_matrix_without_agvs_is_a_single_route(client):
    body = _matrix_body()
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    check_plan(body, r.json())


# ------------------------------------------------------------------ time limits (single AGV too)


def test_a_tiny_limit_answers_with_a_valid_plan_and_says_why(planner):
    """5 ms for 1,000 stops: the matrices alone take longer; the answer is the greedy tour,
    valid and recomputable, and the report says what the limit cut short."""
    from service.instances import tsp_coords, tsp_request

    body = tsp_request(tsp_coords(1000, 2), solver={"time_limit_ms": 5, "seed": 1})
    resp = plan(planner, body)
    check_plan(body, resp)
    assert resp["solver"]["iterations"] == 0 and resp["solver"]["warnings"]
    assert any("greedy" in w for w in resp["solver"]["warnings"])


def test_convergence_can_be_switched_off(planner):
    body = tiny_request()
    body["solver"] = {"time_limit_ms": 300, "seed": 1, "stop_when_converged": False}
    resp = plan(planner, body)
    assert resp["solver"]["stopped_by"] == "time_limit" and resp["solver"]["elapsed_ms"] >= 250
    body["solver"]["stop_when_converged"] = True
    resp = plan(planner, body)
    assert resp["solver"]["stopped_by"] == "converged" and resp["solver"]["elapsed_ms"] < 250


def test_a_converging_fleet_search_stops_by_work_not_by_a_quiet_spell(planner, monkeypatch):
    """The fleet's stop is its annealing's coolings: a long limit does not keep a small
    search running, and a longer first cooling searches on."""
    from service.planning.planner import fleet_coolings

    body = fleet_request(40, 4, 3, solver={"time_limit_ms": 20_000, "seed": 5})
    first = plan(planner, body)
    check_plan(body, first)
    assert first["solver"]["stopped_by"] == "converged" and first["solver"]["elapsed_ms"] < 5_000
    assert fleet_coolings(planner.settings, 20).progress() == 0.0
    assert fleet_coolings(planner.settings, 100)._length == 100_000
    monkeypatch.setattr(planner.settings, "fleet_converge_min_steps", 100_000)
    longer = plan(planner, body)
    assert longer["solver"]["iterations"] > first["solver"]["iterations"]


def test_a_rerouted_plan_costs_what_the_report_says_and_prices_average():
    """fleet.rerouted costs a plan exactly as the report does, on its re-routed legs; the
    congestion prices average the flows they are given and never make a leg cheaper."""
    from service.aco import MaxIterations
    from service.aco.fleet import FleetParams, solve_fleet
    from service.planning.fleet import CongestionPrices, fleet_data, rerouted
    from service.planning.report import PlannedRoute, report

    body = fleet_request(60, 6, seed=3, levels=3, aisles=6, slots=12)
    req = PlanRequest.model_validate(body)
    problem = build_problem(req)
    data, _ = fleet_data(problem, req)
    res = solve_fleet(data, None, FleetParams(chain=200), MaxIterations(3), seed=1)
    routes = [PlannedRoute(a.id, [0, *stops, 0]) for a, stops in zip(req.agvs, res.routes)]
    cost, with_arcs, flow = rerouted(problem, req, routes, [np.inf] * len(routes))
    _, totals = report(problem, req, with_arcs, [])
    assert cost == pytest.approx(totals.cost, rel=1e-9)
    _, shortest = report(problem, req, routes, [])
    assert cost <= shortest.cost + 1e-9 and flow.sum() > 0
    prices = CongestionPrices(problem, req)
    prices.update(flow)
    prices.update(3 * flow)
    assert np.allclose(prices.mean, 2 * flow)
    priced = prices.data(data)
    assert (priced.cost >= data.cost - 1e-9).all() and (priced.cost > data.cost + 1e-9).any()
    assert (priced.priority == data.priority).all() and (priced.v_cap == data.v_cap).all()


def test_a_seeded_fleet_plan_bounded_by_iterations_does_not_depend_on_the_clock(planner, monkeypatch):
    """The chain grows with the ants' measured time only under a time limit: bounded by
    iterations alone, a seeded plan is the same however fast the machine (here: however
    many steps the clock would have asked for)."""
    import random

    import service.aco.fleet as aco_fleet

    body = fleet_request(40, 4, 3, solver={"iterations": 3, "seed": 5})
    first = plan(planner, body)
    monkeypatch.setattr(aco_fleet._Pace, "steps_in", lambda self, seconds: random.randint(0, 50_000))
    again = plan(planner, body)
    assert [r["stops"] for r in again["routes"]] == [r["stops"] for r in first["routes"]]
    assert again["totals"]["cost"] == first["totals"]["cost"]


def fleet_params_of_each_solve(monkeypatch) -> list:
    """The FleetParams of every solve_fleet call the planner makes (one per phase)."""
    import service.planning.planner as planner_module

    seen = []
    solve = planner_module.solve_fleet

    def spy(data, eta, params, *args, **kwargs):
        seen.append(params)
        return solve(data, eta, params, *args, **kwargs)

    monkeypatch.setattr(planner_module, "solve_fleet", spy)
    return seen


def small_fleet_body(agv_traffic: float | None) -> dict:
    """A 30-cargo, 3-AGV request bounded by iterations; agv_traffic 0 keeps routes from
    congesting each other (None: the default cost model, where they do)."""
    body = fleet_request(30, 3, 3, solver={"iterations": 3, "seed": 2})
    if agv_traffic is not None:
        body["cost_model"] = {**body.get("cost_model", {}), "agv_traffic": agv_traffic}
    return body


@pytest.mark.parametrize("agv_traffic, resumes", [(None, True), (0.0, False)])
def test_the_annealing_resumes_from_the_best_plan_only_where_routes_congest(planner, monkeypatch,
                                                                             agv_traffic, resumes):
    """Where routes congest each other the search runs in short phases on re-priced costs,
    and there the annealing goes on from the best plan when it is cheaper (measured 0.35%
    cheaper on warehouse fleets); one long search without congestion keeps its own walk."""
    seen = fleet_params_of_each_solve(monkeypatch)
    plan(planner, small_fleet_body(agv_traffic))
    assert seen and {p.resume_from_best for p in seen} == {resumes}


@pytest.mark.parametrize("agv_traffic", [None, 0.0])
def test_the_route_pool_runs_only_where_routes_do_not_congest_each_other(planner, monkeypatch, agv_traffic):
    """The pool's model is exact where a route's cost is its own: a search without congestion
    keeps one; one whose phases re-price the legs keeps none (a pool there bought nothing,
    bench/RESULTS.md)."""
    seen = fleet_params_of_each_solve(monkeypatch)
    plan(planner, small_fleet_body(agv_traffic))
    pools = [p.route_pool for p in seen]
    if agv_traffic is None:
        assert len(pools) > 1 and not any(pools)
    else:
        assert pools == [True]


def test_the_report_reserve_counts_the_legs_and_edge_records_of_moving_routes():
    """report_seconds: twice 25 us a leg and 3.6 us an edge record, over the routes that
    move; an idle AGV's route writes nothing."""
    from service.planning.report import PlannedRoute

    routes = [PlannedRoute(agv="a", places=[0, 3, 4, 0], arcs=[np.arange(5), np.arange(2), np.arange(7)]),
              PlannedRoute(agv="b", places=[0, 0])]
    assert report_seconds(routes) == pytest.approx(2 * (25e-6 * 3 + 3.6e-6 * 14))
    assert report_seconds([routes[1]]) == 0.0


def test_a_phase_ends_its_annealing_at_its_share():
    """A congesting search's phase reads as done once its share of the schedule is reached,
    so the annealing chain (which runs while progress < 1) ends there, not at the end of
    its iteration: the phase's plan is then re-routed with the time that was kept for it."""
    at = [0.1]
    phase = _Phase(MultipleCriteria([MaxRuntime(60.0)]), lambda: at[0], until=0.2)
    assert progress(phase) < 0.01  # the request's own clock: a minute, barely started
    assert not phase(1.0)
    at[0] = 0.2
    assert progress(phase) == 1.0
    assert phase(1.0) and not phase.outer and not phase.cut_short()
