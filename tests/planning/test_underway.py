"""AGVs under way (issue 23, first part): cargo on board, committed next stops."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.config import Settings
from service.domain.errors import InvalidRequest
from service.domain.schemas import PlanRequest
from service.instances import fleet_request
from service.planning.planner import Planner
from tests.conftest import tiny_request
from tests.recompute import check_answer, check_plan


@pytest.fixture(scope="module")
def planner(tmp_path_factory) -> Planner:
    return Planner(Settings(model_store=tmp_path_factory.mktemp("store"), warmup=False))


def _plan(planner: Planner, body: dict) -> dict:
    return planner.plan(PlanRequest.model_validate(body)).model_dump(mode="json", by_alias=True)


def _two(**first) -> dict:
    body = tiny_request(iterations=5, seed=3)
    body["agvs"] = [{"id": "a1", **first}, {"id": "a2"}]
    return body


def test_cargo_on_board_counts_toward_the_load_and_is_not_visited(planner):
    body = _two(on_board=["p1"], capacity={"weight": 12})  # p1 weighs 10: 2 left
    plan = _plan(planner, body)
    check_plan(body, plan)
    (a1,) = [r for r in plan["routes"] if r["agv"] == "a1"]
    assert a1["on_board"] == ["p1"] and "p1" not in [s for r in plan["routes"] for s in r["stops"]]
    assert a1["load"]["weight"] <= 12 and a1["load"]["items"] == len(a1["stops"]) + 1


def test_an_agv_with_cargo_on_board_and_nothing_else_still_drives_to_its_end(planner):
    body = _two(on_board=["p1"], capacity={"items": 1}, end="h")  # full: it takes nothing more
    plan = _plan(planner, body)
    check_plan(body, plan)
    (a1,) = [r for r in plan["routes"] if r["agv"] == "a1"]
    assert a1["stops"] == [] and a1["on_board"] == ["p1"] and a1["legs"][-1]["to"] == "end"
    assert a1["distance"] > 0


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations(["p1", "p2", "p3", "p4"]), cut=st.integers(0, 4), split=st.integers(0, 4))
def test_committed_stops_are_never_reordered_or_dropped(planner, order, cut, split):
    """Any committed prefixes over the two AGVs: each route starts with its own, in order."""
    committed = order[:cut]
    body = _two(committed=committed[:split])
    body["agvs"][1]["committed"] = committed[split:]
    plan = _plan(planner, body)
    check_plan(body, plan)  # asserts every route starts with its committed stops
    routes = {r["agv"]: r["stops"] for r in plan["routes"]}
    for agv in body["agvs"]:
        assert routes.get(agv["id"], [])[:len(agv["committed"])] == agv["committed"]


def test_a_fleet_under_way_plans_the_rest(planner):
    body = fleet_request(30, 3, seed=8, levels=2, aisles=4, slots=8, solver={"iterations": 5, "seed": 1})
    ids = [c["id"] for c in body["cargo"]]
    body["agvs"][0]["committed"] = ids[:3]
    body["agvs"][1]["on_board"] = ids[3:5]
    body["agvs"][1]["committed"] = ids[5:6]
    plan = _plan(planner, body)
    check_plan(body, plan)


@pytest.mark.parametrize(("agv", "code", "field"), [
    ({"committed": ["p1", "nope"]}, "unknown_cargo", "agvs[0].committed[1]"),
    ({"on_board": ["p2"], "committed": ["p2"]}, "duplicate_cargo", "agvs[0].committed[0]"),
    ({"on_board": ["p1"], "committed": ["p3"], "capacity": {"weight": 12}}, "over_capacity", "agvs[0].committed"),
    ({"on_board": ["p1", "p3"], "capacity": {"items": 1}}, "over_capacity", "agvs[0].on_board"),
    ({"committed": ["p3", "p4"], "max_distance": 3}, "over_max_distance", "agvs[0].committed"),
    # Served in time, but not back at its end before the shift ends (was a 500).
    ({"committed": ["p3"], "shift": {"start": 0, "end": 1}}, "committed_late", "agvs[0].committed"),
    # Cargo on board rides to its end: a way there beyond max_distance or the shift (were a 500
    # and a plan over its max_distance).
    ({"start": "e", "end": "h", "on_board": ["p1"], "max_distance": 1}, "over_max_distance", "agvs[0].on_board"),
    ({"start": "e", "end": "h", "on_board": ["p1"], "shift": {"start": 0, "end": 1}}, "shift_too_short",
     "agvs[0].shift"),
])
def test_what_cannot_be_kept_is_a_422_naming_the_field(planner, agv, code, field):
    with pytest.raises(InvalidRequest) as err:
        planner.plan(PlanRequest.model_validate(_two(**agv)))
    assert (err.value.code, err.value.field) == (code, field)


def test_the_same_checks_through_http(client):
    body = _two(committed=["p1", "nope"])
    for path in ("/v1/plans", "/v1/plan-jobs"):
        r = client.post(path, json=body)
        assert r.status_code == 422 and r.json()["error"]["field"] == "agvs[0].committed[1]"


def test_a_baseline_is_the_warm_start_and_the_answer_counts_its_changes(planner):
    body = fleet_request(24, 3, seed=4, levels=2, aisles=4, slots=8, solver={"iterations": 4, "seed": 1})
    first = _plan(planner, body)
    baseline = {"routes": [{"agv": r["agv"], "stops": r["stops"]} for r in first["routes"]]}
    again = {**body, "baseline": baseline, "solver": {"iterations": 1, "seed": 9}}
    plan = _plan(planner, again)
    check_plan(again, plan)
    served = sum(len(r["stops"]) for r in first["routes"])
    c = plan["changes"]
    assert c["kept"] + c["moved"] + c["reordered"] + c["new"] == sum(len(r["stops"]) for r in plan["routes"])
    assert c["penalty"] == 0.0  # no change_penalty
    assert c["new"] == 0 and c["dropped"] <= len(first["unassigned"]) + served
    assert plan["totals"]["cost"] <= first["totals"]["cost"] + 1e-6  # from the baseline, never worse
    # A new order and one gone: the new one is new, the gone one dropped.
    gone = first["routes"][0]["stops"][0]
    changed = {**again, "cargo": [c for c in body["cargo"] if c["id"] != gone] + [{**body["cargo"][0], "id": "late"}]}
    plan = _plan(planner, changed)
    check_plan(changed, plan)
    assert plan["changes"]["new"] == 1 and plan["changes"]["dropped"] >= 1
    assert "changes" not in _plan(planner, body)


def test_a_baseline_over_capacity_now_is_cut_to_what_fits(planner):
    body = _two(capacity={"items": 1})
    body["baseline"] = {"routes": [{"agv": "a1", "stops": ["p1", "p2", "p3"]}, {"agv": "a2", "stops": ["p4", "gone"]}]}
    plan = _plan(planner, body)
    check_plan(body, plan)
    assert plan["changes"]["dropped"] >= 1  # 'gone' is no cargo now


@pytest.mark.parametrize(("baseline", "agvs", "code", "field"), [
    ({"routes": [{"agv": "nobody", "stops": []}]}, True, "unknown_agv", "baseline.routes[0].agv"),
    ({"routes": [{"agv": "a1", "stops": []}, {"agv": "a1", "stops": []}]}, True, "duplicate_agv",
     "baseline.routes[1].agv"),
    ({"routes": []}, False, "baseline_without_agvs", "baseline"),
])
def test_a_bad_baseline_is_a_422(planner, baseline, agvs, code, field):
    body = _two() if agvs else tiny_request()
    body["baseline"] = baseline
    with pytest.raises(InvalidRequest) as err:
        planner.plan(PlanRequest.model_validate(body))
    assert (err.value.code, err.value.field) == (code, field)


def _on_edge(position: dict, **agv) -> dict:
    body = tiny_request()
    body["agvs"] = [{"id": "x", "position": position, **agv}, {"id": "y"}]
    return body


def test_an_agv_on_an_edge_first_finishes_it(client):
    """x is a quarter along a -> b: its route starts with the rest of that edge (0.75 of
    its length, time and congestion), and with nothing to serve it still drives it."""
    for agv in ({}, {"shift": {"start": 1.0}}):
        body = _on_edge({"edge": ["a", "b"], "offset": 0.25}, **agv)
        plan = client.post("/v1/plans", json=body).json()
        check_plan(body, plan)
        x = next(r for r in plan["routes"] if r["agv"] == "x")
        first = x["legs"][0]["edges"][0]
        assert x["legs"][0]["path"][:2] == ["x@position", "b"] and first["edge"] == 0
        assert first["length"] == pytest.approx(0.75)


def test_an_agv_on_a_one_way_edge_drives_it_its_way(client):
    """c -> g is one-way (the request's other g - c edge is 4 long and two-way)."""
    body = _on_edge({"edge": ["c", "g"], "offset": 0.5})
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    x = next(r for r in plan["routes"] if r["agv"] == "x")
    assert x["legs"][0]["path"][:2] == ["x@position", "g"]
    body["warehouse"]["edges"] = [e for e in body["warehouse"]["edges"] if (e["source"], e["target"]) != ("g", "c")]
    body["agvs"][0]["position"] = {"edge": ["g", "c"], "offset": 0.5}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and r.json()["error"]["field"] == "agvs[0].position.edge"


@pytest.mark.parametrize("agv, field", [
    ({"position": {"edge": ["a", "b"], "offset": 2.0}}, "agvs[0].position.offset"),
    ({"position": {"edge": ["a", "h"], "offset": 0.0}}, "agvs[0].position.edge"),
    ({"position": "a", "start": "a"}, "agvs[0]"),
    ({"available_at": 50, "shift": {"start": 0, "end": 10}}, "agvs[0]"),  # was a 500
])
def test_bad_positions_and_availability_are_a_422_naming_the_field(client, agv, field):
    body = tiny_request()
    body["agvs"] = [{"id": "x", **agv}]
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"] == field


@pytest.mark.parametrize("drop, error", [("sink", ("undeliverable", "agvs[0].on_board")),
                                         ("spring", ("unreachable", "cargo[0].deliver_to"))],
                         ids=["no way back from it", "no way to it"])
def test_an_order_on_board_whose_drop_cannot_be_driven_is_a_422(client, drop, error):
    """An AGV carries a transport order to a node it cannot leave, or reach: a 422 naming
    the field (the first had driven a leg of cost 1e18, and its report looped on the missing
    path until memory ran out; a random-graph fuzz found it)."""
    body = tiny_request()
    body["warehouse"]["nodes"] += [{"id": "sink", "x": 1, "y": 2, "z": 0}, {"id": "spring", "x": 2, "y": 2, "z": 0}]
    body["warehouse"]["edges"] += [{"source": "b", "target": "sink", "directed": True},
                                   {"source": "spring", "target": "b", "directed": True}]
    body["cargo"][0]["deliver_to"] = drop
    body["agvs"] = [{"id": "x", "on_board": [body["cargo"][0]["id"]]}]
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert (r.json()["error"]["code"], r.json()["error"]["field"]) == error


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_agvs_under_way_on_a_graph_recompute(client, data):
    """Property: on the tiny warehouse, AGVs on random edges (or nodes) with random cargo,
    some of it transport orders, one carried, a shift or not: a plan that recomputes, or a
    422 that names a field."""
    body = tiny_request(iterations=2, seed=1)
    wh = body["warehouse"]
    nodes = [n["id"] for n in wh["nodes"]]
    for c in body["cargo"]:
        if data.draw(st.booleans()):
            c["deliver_to"] = data.draw(st.sampled_from(nodes))
    agvs = []
    for k in range(data.draw(st.integers(1, 3))):
        agv = {"id": f"v{k}", "capacity": {"weight": data.draw(st.sampled_from([12.0, 20.0]))}}
        if data.draw(st.booleans()):
            e = data.draw(st.sampled_from(wh["edges"]))
            forward = e.get("directed") or data.draw(st.booleans())
            agv["position"] = {"edge": [e["source"], e["target"]] if forward else [e["target"], e["source"]],
                               "offset": data.draw(st.floats(0, 1))}
        if data.draw(st.booleans()):
            agv["shift"] = {"start": data.draw(st.floats(0, 5)), "end": data.draw(st.floats(60, 400))}
        agvs.append(agv)
    orders = [c["id"] for c in body["cargo"] if "deliver_to" in c]
    if orders and data.draw(st.booleans()):
        agvs[-1]["on_board"] = [orders[0]]
    body["agvs"] = agvs
    check_answer(body, client.post("/v1/plans", json=body))
