"""Time windows and shifts (issue 22): service starts inside each cargo's window (waiting
for it is allowed), every AGV works inside its shift, every time recomputes from the
request (tests/recompute.py), and what no AGV can serve in time is unassigned with its
reason. Bad windows are a 422 naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from service.aco import MaxIterations
from service.aco.fleet import FleetParams, solve_fleet
from service.aco.routes import make_data
from tests.conftest import tiny_request
from tests.recompute import check_plan


def _on_time(routes, time, ready, due, service, shift, speed=None) -> bool:
    pace = 1.0 / (np.ones(len(routes)) if speed is None else speed)
    for k, route in enumerate(routes):
        t, prev = shift[k, 0], 0  # leaves the depot at its shift's start
        for c in route:
            t = max(ready[c], t + service[prev] + pace[k] * time[prev, c])
            if t > due[c] + 1e-9:
                return False
            prev = c
        if route and t + service[prev] + pace[k] * time[prev, 0] > shift[k, 1] + 1e-9:
            return False
    return True


def _windows(rng, m: int, horizon: float, width: tuple[float, float], service: float):
    """Random windows (ready in [0, horizon), of random width) and one service time; none
    at the depot, place 0."""
    ready = rng.uniform(0, horizon, m)
    due = ready + rng.uniform(*width, m)
    ready[0], due[0] = -np.inf, np.inf
    times = np.full(m, service)
    times[0] = 0.0
    return ready, due, times


def _depot_data(dist, time, ready, due, service, shift, weights=None, capacity=np.inf, speed=None):
    """Every place but 0 a customer; every vehicle from and to place 0."""
    m, k = dist.shape[0], shift.shape[0]
    demand = np.zeros((m, 3))
    demand[1:, 0] = 0.0 if weights is None else weights
    demand[1:, 2] = 1
    priority = np.ones(m)
    priority[0] = 0
    cap = np.full((k, 3), np.inf)
    cap[:, 0] = capacity
    return make_data(dist, dist, demand, priority, np.zeros(k, np.int32), np.zeros(k, np.int32), cap,
                     np.full(k, np.inf), time=time, ready=ready, due=due, service=service, v_shift=shift,
                     v_speed=speed)


@pytest.mark.parametrize("seed", range(6))
def test_every_fleet_move_keeps_the_routes_on_time(seed):
    """Random tight windows on asymmetric travel times (which break the triangle inequality):
    whatever the moves, construction and ruin-and-recreate did, every route is on time."""
    rng = np.random.default_rng(seed)
    m, k = 40, 5
    xy = rng.uniform(0, 100, (m, 2))
    dist = np.abs(xy[:, None] - xy[None]).sum(-1)
    time = dist * rng.uniform(0.5, 1.5, (m, m))  # asymmetric, not a metric
    np.fill_diagonal(time, 0.0)
    ready, due, service = _windows(rng, m, 300, (10, 80), 5.0)
    shift = np.column_stack([rng.uniform(0, 50, k), rng.uniform(350, 500, k)])  # 2-opt* meets other ends
    data = _depot_data(dist, time, ready, due, service, shift, weights=rng.integers(1, 10, m - 1), capacity=40)
    res = solve_fleet(data, None, FleetParams(chain=300), MaxIterations(6), seed=seed)
    assert _on_time(res.routes, time, ready, due, service, shift)
    served = sum(len(r) for r in res.routes)
    assert served + len(res.unserved) == m - 1 and served >= (m - 1) // 2


def test_each_move_accepted_leaves_every_route_on_time():
    """Every move kernel on its own, from random plans, on travel times without the
    triangle inequality and shifts ending apart: whenever a move applies, the plan it
    leaves is on time (checked here from the routes alone)."""
    from service.aco.route_search import construct, or_opt, relocate, swap, two_opt, two_opt_star
    from service.aco.routes import clear, get_routes, new_scratch, new_sol, recount

    rng = np.random.default_rng(7)
    m, k = 30, 4
    dist = rng.uniform(5, 50, (m, m))
    time = dist * rng.uniform(0.3, 1.7, (m, m))
    np.fill_diagonal(dist, 0.0)
    np.fill_diagonal(time, 0.0)
    ready, due, service = _windows(rng, m, 200, (20, 150), 2.0)
    shift = np.column_stack([np.zeros(k), rng.uniform(250, 400, k)])
    speed = np.array([1.0, 1.0, 0.6, 1.7])  # vehicles apart: 2-opt* and moves between them
    data = _depot_data(dist, time, ready, due, service, shift, speed=speed)
    s, x = new_sol(data), new_scratch(data)
    custs = np.arange(1, m, dtype=np.int32)
    cand = np.tile(custs, (m, 1))
    applied = 0
    for trial in range(60):
        clear(data, s)
        construct(data, s, x, np.ones((m, m)), np.ones((m, m)), cand, custs, trial)
        recount(data, s)
        assert _on_time(get_routes(data, s), time, ready, due, service, shift, speed)
        for _ in range(200):
            served = [c for c in range(1, m) if s.route[c] >= 0]
            if len(served) < 2:
                break
            u, v = (int(c) for c in rng.choice(served, 2, replace=False))
            kind = int(rng.integers(6))
            if kind == 0:
                ok = relocate(data, s, u, v if rng.random() < 0.8 else m + 2 * int(rng.integers(k)))
            elif kind == 1:
                ok = swap(data, s, u, v)
            elif kind == 2:
                ok = or_opt(data, s, u, int(rng.integers(2, 4)), v, bool(rng.integers(2)))
            elif kind == 3:
                ok = s.route[u] == s.route[v] and s.pos[u] < s.pos[v] and two_opt(data, s, u, v)
            else:
                ok = two_opt_star(data, s, u, v if kind == 4 else int(s.pred[v]))
            if ok:
                applied += 1
                assert _on_time(get_routes(data, s), time, ready, due, service, shift, speed), (kind, u, v)
    assert applied > 100


def test_windows_without_a_time_matrix_are_refused():
    m = 3
    with pytest.raises(ValueError, match="time matrix"):
        make_data(np.zeros((m, m)), np.zeros((m, m)), np.zeros((m, 3)), np.array([0.0, 1, 1]),
                  np.zeros(1, np.int32), np.zeros(1, np.int32), np.full((1, 3), np.inf), np.full(1, np.inf),
                  due=np.array([np.inf, 5.0, np.inf]))


def _line(windows: dict, **extra) -> dict:
    """Cargo on a line, 10 apart, from the depot at 0."""
    cargo = [{"id": c, "x": 10.0 * (k + 1), "y": 0.0} for k, c in enumerate("abcd")]
    for c in cargo:
        if c["id"] in windows:
            c["window"] = windows[c["id"]]
    return {"depot": {"x": 0, "y": 0}, "cargo": cargo, "solver": {"time_limit_ms": 400, "seed": 1}, **extra}


def test_windows_set_the_order_and_early_agvs_wait(client):
    """a (10 away) is ready only at 200: the route serves the others on its way out and a
    on its way back, waiting for it; with no agvs the request is planned as a fleet of one."""
    body = _line({"d": {"due": 45}, "a": {"ready": 200}})
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    route = plan["routes"][0]
    assert route["stops"] == ["b", "c", "d", "a"]
    a = route["visits"][-1]
    assert a["start"] == 200 and a["wait"] == pytest.approx(200 - a["arrival"]) and a["wait"] > 0
    assert plan["totals"]["wait"] == pytest.approx(sum(v["wait"] for v in route["visits"]))


def test_cargo_no_agv_serves_in_time_is_unassigned_with_its_reason(client):
    body = _line({"d": {"due": 30}}, agvs=[{"id": "x"}, {"id": "y", "shift": {"start": 5, "end": 70}}])
    body["cargo"][2]["window"] = {"ready": 65}  # c: reached in time, but the shifts end before it gets back
    body["agvs"][0]["shift"] = {"end": 90}
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    reasons = {u["id"]: u["reason"] for u in plan["unassigned"]}
    assert reasons == {"d": "time_window", "c": "shift"}
    for route in plan["routes"]:
        if route["agv"] == "y":
            assert route["start_time"] == 5.0 and route["end_time"] <= 70.0


@pytest.mark.parametrize("extra, field", [({}, "node"), ({"window": {"ready": 0, "due": 100}}, "node"),
                                          ({"deliver_to": "b"}, "node"), ({"node": "b", "deliver_to": "sink"}, "deliver_to")],
                         ids=["plain", "window", "transport order", "a drop with no way back"])
def test_a_single_route_that_cannot_reach_a_cargo_is_a_422_with_windows_too(client, extra, field):
    """A request without AGVs is planned as a fleet of one where it has windows or transport
    orders; a cargo, or a drop, the depot cannot reach or return from is still the 422 it is
    without them, not an unassigned cargo (a random-graph fuzz found the two answers apart)."""
    body = tiny_request(iterations=2)
    body["warehouse"]["nodes"] += [{"id": "lone", "x": 9, "y": 9, "z": 0}, {"id": "sink", "x": 1, "y": 2, "z": 0}]
    body["warehouse"]["edges"].append({"source": "b", "target": "sink", "directed": True})
    body["cargo"].append({"id": "far", "node": "lone", **extra})
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["error"] | {"message": None} == {"code": "unreachable", "message": None,
                                                       "field": f"cargo[{len(body['cargo']) - 1}].{field}"}


def test_a_graph_plan_keeps_windows_on_its_legs_times(client):
    """On a warehouse graph the legs take their edges' free-flow times plus congestion."""
    body = tiny_request()
    body["agvs"] = [{"id": "agv-1"}, {"id": "agv-2", "shift": {"start": 1.0}}]
    body["cargo"][0]["window"] = {"ready": 30.0}
    body["cargo"][1]["window"] = {"due": 20.0}
    body["warehouse"]["edges"][0]["free_flow_time"] = 3.0
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    check_plan(body, r.json())


@pytest.mark.parametrize("where, window, field", [
    ("cargo", {"ready": 10, "due": 5}, "cargo[0].window"),
    ("cargo", {"ready": -1}, "cargo[0].window.ready"),
    ("agv", {"start": 10, "end": 5}, "agvs[0].shift"),
])
def test_bad_windows_and_shifts_are_a_422_naming_the_field(client, where, window, field):
    body = _line({}, agvs=[{"id": "x"}])
    if where == "cargo":
        body["cargo"][0]["window"] = window
    else:
        body["agvs"][0]["shift"] = window
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422
    assert r.json()["error"]["field"] == field


def test_committed_stops_that_miss_their_window_are_a_422(client):
    body = _line({"b": {"due": 5}}, agvs=[{"id": "x", "committed": ["b"]}])
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and "agvs[0].committed" in r.text


def test_an_agv_available_later_starts_its_route_then(client):
    """available_at (issue 23): the route leaves when the AGV is at its start, or at its
    shift's start if later; alone it gives the plan a clock, with windows it is kept."""
    body = _line({}, agvs=[{"id": "x", "available_at": 12.0}, {"id": "y", "available_at": 3.0,
                                                                  "shift": {"start": 7.0}}])
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    starts = {r["agv"]: r["start_time"] for r in plan["routes"]}
    assert starts.get("x", 12.0) == 12.0 and starts.get("y", 7.0) == 7.0
    body["cargo"][0]["window"] = {"due": 18.0}  # a is 10 away: only y (there at 17) is in time
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    assert next(r["agv"] for r in plan["routes"] if "a" in r["stops"]) == "y"


def test_a_faster_agv_reaches_what_a_slower_one_cannot(client):
    """speed: an AGV's legs take their time / speed; d (40 away, due 25) is for the fast one."""
    body = _line({"d": {"due": 25.0}}, agvs=[{"id": "slow"}, {"id": "fast", "speed": 2.0}])
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    assert next(r["agv"] for r in plan["routes"] if "d" in r["stops"]) == "fast"
    body["agvs"][1]["speed"] = 1.0
    plan = client.post("/v1/plans", json=body).json()
    assert [u["reason"] for u in plan["unassigned"]] == ["time_window"]


def _two_ways(due: float | None) -> tuple:
    """Two AGVs from d to cargo at a: the direct edge (length 1) is narrow, the way round
    through x is 3 long, so the second route's legs re-route around the first's flow."""
    from service.domain.problem import build_problem
    from service.domain.schemas import PlanRequest
    from service.planning.report import PlannedRoute

    body = {
        "warehouse": {"nodes": [{"id": i, "x": x, "y": y} for i, x, y in
                                (("d", 0, 0), ("a", 1, 0), ("x", 0.5, 1.0))],
                      "edges": [{"source": "d", "target": "a", "length": 1.0, "capacity": 0.05},
                                {"source": "d", "target": "x", "length": 1.5},
                                {"source": "x", "target": "a", "length": 1.5}]},
        "depot": "d",
        "cargo": [{"id": "c1", "node": "a"}, {"id": "c2", "node": "a", **({"window": {"due": due}} if due else {})}],
        "agvs": [{"id": "v1"}, {"id": "v2"}],
        "cost_model": {"agv_traffic": 1.0, "delta": 1.0},
    }
    req = PlanRequest.model_validate(body)
    problem = build_problem(req)
    routes = [PlannedRoute(agv="v1", places=[0, 1, 0]), PlannedRoute(agv="v2", places=[0, 2, 0])]
    return problem, req, routes


def test_a_timed_plan_re_routes_a_leg_only_where_its_route_stays_on_time():
    from service.planning import fleet

    problem, req, routes = _two_ways(None)
    static = fleet.route_legs(problem, routes)
    free = fleet.reroute_legs(problem, req, routes, [np.inf, np.inf])
    assert any(not np.array_equal(a, b) for ls, ks in zip(free, static) for a, b in zip(ls, ks)), \
        "without windows a leg leaves the crowded edge"
    problem, req, routes = _two_ways(1.5)  # c2 reached directly at 1, round at 3
    clock = fleet.LegClock(problem, req)
    legs = fleet.reroute_legs(problem, req, routes, [np.inf, np.inf], clock=clock)
    assert np.array_equal(legs[1][0], static[1][0]), "c2's way there stays direct: round it would be late"
    for k, (route, ls) in enumerate(zip(routes, legs)):
        assert clock.on_time(k, route.places, [clock.leg(leg) for leg in ls])


def test_soft_windows_serve_late_at_lateness_times_priority(client):
    """With cost_model.lateness a window no AGV can meet is served late, not unassigned:
    each unit of time late costs lateness x the cargo's priority, in the route's cost."""
    hard = _line({"d": {"due": 30}}, agvs=[{"id": "x"}])  # d is 40 away
    plan = client.post("/v1/plans", json=hard).json()
    check_plan(hard, plan)
    assert [u["id"] for u in plan["unassigned"]] == ["d"] and "late_cost" not in plan["totals"]
    soft = _line({"d": {"due": 30}}, agvs=[{"id": "x"}], cost_model={"lateness": 2.0})
    soft["cargo"][3]["priority"] = 3.0
    plan = client.post("/v1/plans", json=soft).json()
    check_plan(soft, plan)
    assert plan["unassigned"] == []
    route = plan["routes"][0]
    d = next(v for v in route["visits"] if v["cargo"] == "d")
    assert d["late"] >= 10.0 - 1e-9
    assert route["late_cost"] == pytest.approx(2.0 * 3.0 * d["late"])
    assert plan["totals"]["late_cost"] == pytest.approx(route["late_cost"])
    assert plan["totals"]["cost"] == pytest.approx(sum(leg["cost"] for leg in route["legs"]) + route["late_cost"])


@pytest.mark.parametrize("priority_d, first", [(1.0, "a"), (10.0, "d")])
def test_soft_windows_weigh_lateness_by_priority(client, priority_d, first):
    """a (10 to the east, due 10) and d (40 to the west, due 40): either order drives 100,
    and whichever comes second is late (a by 80, d by 20); the plan makes late the one
    whose lateness costs less."""
    body = {"depot": {"x": 0, "y": 0}, "solver": {"time_limit_ms": 300, "seed": 1},
            "cost_model": {"lateness": 1.0},
            "cargo": [{"id": "a", "x": 10.0, "y": 0.0, "window": {"due": 10.0}},
                      {"id": "d", "x": -40.0, "y": 0.0, "window": {"due": 40.0}, "priority": priority_d}]}
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    assert plan["routes"][0]["stops"][0] == first
    assert plan["totals"]["late_cost"] == pytest.approx(20.0 if first == "a" else 80.0)


def test_soft_windows_price_a_late_drop_on_a_warehouse_fleet(client):
    """A transport order's deliver_window is soft too, on a graph, with re-routed legs."""
    body = tiny_request(iterations=4)
    body["agvs"] = [{"id": "agv-1"}, {"id": "agv-2", "shift": {"end": 500.0}}]
    body["cargo"][0]["deliver_to"] = "h"
    body["cargo"][0]["deliver_window"] = {"due": 1.0}
    body["cargo"][1]["window"] = {"due": 0.5}
    body["cost_model"]["lateness"] = 0.5
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    plan = r.json()
    check_plan(body, plan)
    assert plan["unassigned"] == [] and plan["totals"]["late_cost"] > 0


def test_a_negative_lateness_is_a_422_naming_it(client):
    r = client.post("/v1/plans", json=_line({}, cost_model={"lateness": -1.0}))
    assert r.status_code == 422 and r.json()["error"]["field"] == "cost_model.lateness"


@pytest.mark.parametrize("seed", range(3))
def test_a_soft_window_plan_costs_its_legs_and_its_lateness(seed):
    """Engine: with soft windows (no due binds) the plan's cost is its legs' cost plus
    late_weight x lateness at the earliest service starts, recomputed here from its routes."""
    rng = np.random.default_rng(seed)
    m, k = 30, 3
    xy = rng.uniform(0, 100, (m, 2))
    dist = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1))
    ready, due, service = _windows(rng, m, 200.0, (5.0, 30.0), 2.0)
    shift = np.tile([0.0, np.inf], (k, 1))
    weight = rng.uniform(0.5, 3.0, m)
    weight[0] = 0.0
    demand = np.zeros((m, 3))
    demand[1:, 2] = 1
    priority = np.ones(m)
    priority[0] = 0
    data = make_data(dist, dist, demand, priority, np.zeros(k, np.int32), np.zeros(k, np.int32),
                     np.full((k, 3), np.inf), np.full(k, np.inf), time=dist, ready=ready,
                     due=np.full(m, np.inf), service=service, v_shift=shift, late_weight=weight, soft_due=due)
    res = solve_fleet(data, None, FleetParams(chain=300), MaxIterations(3), seed=seed)
    assert res.unserved == []
    legs = late = 0.0
    for route in res.routes:
        t, prev = 0.0, 0
        for c in route:
            legs += dist[prev, c]
            t = max(ready[c], t + service[prev] + dist[prev, c])
            late += weight[c] * max(0.0, t - due[c])
            prev = c
        legs += dist[prev, 0] if route else 0.0
    assert late > 0  # windows this tight: someone is late
    assert res.cost == pytest.approx(legs + late, rel=1e-9)
