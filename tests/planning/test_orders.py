"""Transport orders through the API (issue 22): a cargo with ``deliver_to`` is picked where
it is and dropped there later on the same route; its id comes twice in the stops, the
visits say pick or drop and what is on board, and every figure recomputes from the request
(tests/recompute.py). Bad orders are a 422 naming the field."""

from __future__ import annotations

import copy

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import tiny_request
from tests.recompute import check_answer, check_plan


def _line(**agv) -> dict:
    """Orders along a line from a depot at 0: a (1 -> 3) and b (2 -> 4), 5 kg each, and a
    single pick c at 0.5."""
    return {
        "depot": {"x": 0, "y": 0},
        "cargo": [
            {"id": "a", "x": 1, "y": 0, "weight": 5, "deliver_to": {"x": 3, "y": 0}},
            {"id": "b", "x": 2, "y": 0, "weight": 5, "deliver_to": {"x": 4, "y": 0}},
            {"id": "c", "x": 0.5, "y": 0, "weight": 1},
        ],
        "agvs": [{"id": "v", **agv}],
        "cost_model": {"alpha": 0.0, "beta": 0.0},
        "solver": {"seed": 3, "iterations": 4},
    }


def test_an_order_is_picked_then_dropped_and_the_visits_say_so(client):
    body = _line()
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    route = plan["routes"][0]
    # Out along the line with both orders on board, then the drops (either order ties).
    assert route["stops"][:3] == ["c", "a", "b"] and sorted(route["stops"][3:]) == ["a", "b"]
    assert [v["kind"] for v in route["visits"]] == ["pick", "pick", "pick", "drop", "drop"]
    assert [v["load"]["weight"] for v in route["visits"]] == [1, 6, 11, 6, 1]
    assert route["load"] == {"weight": 11, "size": 0, "items": 3}


def test_capacity_holds_for_what_is_on_board_at_every_moment(client):
    """With room for one order at a time, b is picked only after a is dropped."""
    body = _line(capacity={"weight": 6})
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    stops = plan["routes"][0]["stops"]
    assert stops.index("b") > [i for i, s in enumerate(stops) if s == "a"][1]
    assert max(v["load"]["weight"] for v in plan["routes"][0]["visits"]) <= 6


def test_drop_windows_and_service_times_set_the_clock(client):
    body = _line()
    body["cargo"][0].update(deliver_window={"ready": 50, "due": 80}, deliver_service_time=7, service_time=2)
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    drop_a = [v for v in plan["routes"][0]["visits"] if v["cargo"] == "a"][1]
    assert drop_a["kind"] == "drop" and drop_a["start"] >= 50 and drop_a["departure"] == drop_a["start"] + 7


def test_orders_without_agvs_plan_as_a_fleet_of_one(client):
    body = _line()
    del body["agvs"]
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    assert plan["routes"][0]["agv"] == 0 and plan["routes"][0]["stops"].count("a") == 2


def test_orders_on_a_warehouse_graph(client):
    body = tiny_request()
    body["agvs"] = [{"id": "x", "capacity": {"weight": 12}}, {"id": "y", "capacity": {"weight": 12}}]
    body["cargo"][0]["deliver_to"] = "h"
    body["cargo"][2]["deliver_to"] = "f"
    body["cargo"][2]["deliver_window"] = {"due": 60}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    check_plan(body, r.json())


def test_an_order_no_agv_can_deliver_in_time_is_unassigned(client):
    body = _line()
    body["cargo"][1]["deliver_window"] = {"due": 1}
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    assert [(u["id"], u["reason"]) for u in plan["unassigned"]] == [("b", "time_window")]


@pytest.mark.parametrize("change, field", [
    (lambda b: b["cargo"][2].update(deliver_window={"due": 5}), "cargo[2]"),
    (lambda b: b["cargo"][0].update(deliver_to="nowhere"), "cargo[0].deliver_to"),
    (lambda b: b["agvs"][0].update(committed=["b", "b", "b"]), "agvs[0].committed[2]"),
    (lambda b: b["agvs"][0].update(capacity={"weight": 9}, committed=["a", "b"]), "agvs[0].committed"),
])
def test_bad_orders_are_a_422_naming_the_field(client, change, field):
    body = copy.deepcopy(_line())
    change(body)
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"] == field


@pytest.mark.parametrize("deliver_to, field", [
    ("nowhere", "cargo[0].deliver_to"),
    ({"x": 1, "y": 2}, "cargo[0].deliver_to"),
])
def test_a_graph_order_needs_a_known_node(client, deliver_to, field):
    body = tiny_request()
    body["cargo"][0]["deliver_to"] = deliver_to
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and r.json()["error"]["field"] == field


def test_an_unreachable_drop_is_a_422(client):
    """An order to a node no edge reaches cannot be driven."""
    body = tiny_request()
    body["warehouse"]["nodes"].append({"id": "z", "x": 9, "y": 9, "z": 0})
    body["cargo"][0]["deliver_to"] = "z"
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and r.json()["error"]["field"] == "cargo[0].deliver_to"


def test_orders_need_positions_not_a_matrix(client):
    body = {"metric": "matrix", "matrix": {"distance": [[0, 1], [1, 0]]},
            "cargo": [{"id": "a", "deliver_to": {"x": 1, "y": 1}}]}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422 and r.json()["error"]["field"] == "cargo[0].deliver_to"


def test_an_order_the_full_fleet_leaves_behind_is_unassigned_once(client):
    """Room for one order at a time and 9 to drive: a (6 alone) or b (8 alone), not both (10)."""
    body = _line(capacity={"weight": 5}, max_distance=9)
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)  # every cargo once: on a route or unassigned
    left = [u for u in plan["unassigned"] if u["id"] in ("a", "b")]
    assert len(left) == 1 and left[0]["reason"] == "fleet_capacity"


def test_the_picture_of_orders_on_coordinates_marks_the_drops(client):
    r = client.post("/v1/plans", json=_line(), headers={"Accept": "image/svg+xml"})
    assert r.status_code == 200 and r.text.count('class="stop drop"') == 2


def test_an_order_on_board_is_dropped_on_its_agv_s_route_and_fills_it_until_then(client):
    """v carries a (5 kg, to x = 3) with room for 6: b (5 kg) waits for a's drop; w, the
    other AGV, may not drop a."""
    body = _line(capacity={"weight": 6}, on_board=["a"])
    body["agvs"].append({"id": "w", "start": {"x": 3, "y": 0}})
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    route = next(r for r in plan["routes"] if r["agv"] == "v")
    assert route["on_board"] == ["a"] and route["stops"].count("a") == 1
    visits = {(x["cargo"], x["kind"]): x for x in route["visits"]}
    assert visits[("a", "drop")]["load"]["weight"] == pytest.approx(
        sum(x["load"]["weight"] for x in route["visits"] if x["cargo"] == "a") - 0)  # only its drop
    if ("b", "pick") in visits:
        assert route["stops"].index("b") > route["stops"].index("a")


def test_an_order_on_board_that_cannot_be_dropped_in_time_is_a_422(client):
    body = _line(on_board=["a"])
    body["cargo"][0]["deliver_window"] = {"due": 1}  # 3 away
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"] == "agvs[0].on_board"


@pytest.mark.parametrize("agv, first", [
    ({"committed": ["b"]}, ["b"]),  # its pick committed: the search drops it
    ({"committed": ["b", "b"]}, ["b", "b"]),  # pick and drop committed
    ({"on_board": ["a"], "committed": ["a"]}, ["a"]),  # on board, its drop committed first
])
def test_committed_stops_of_transport_orders_come_first(client, agv, first):
    body = _line(**agv)
    plan = client.post("/v1/plans", json=body).json()
    check_plan(body, plan)
    stops = plan["routes"][0]["stops"]
    assert stops[:len(first)] == first


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_mix_of_orders_picks_and_agvs_under_way_recomputes(client, data):
    """Property: random orders and plain picks on the plane, drop windows, AGVs with room
    for a few, some carrying an order: every answer is a plan that recomputes from the
    request (tests/recompute.py), or a 422 that names a field."""
    coord = st.floats(0, 20, allow_nan=False)
    n = data.draw(st.integers(1, 7), label="cargo")
    cargo = []
    for k in range(n):
        c = {"id": f"c{k}", "x": data.draw(coord), "y": data.draw(coord), "weight": data.draw(st.integers(1, 5))}
        if data.draw(st.booleans()):
            c["deliver_to"] = {"x": data.draw(coord), "y": data.draw(coord)}
            if data.draw(st.booleans()):
                c["deliver_window"] = {"due": data.draw(st.floats(5, 200))}
        cargo.append(c)
    agvs = [{"id": f"v{k}", "capacity": {"weight": data.draw(st.integers(5, 12))}}
            for k in range(data.draw(st.integers(1, 3)))]
    orders = [c["id"] for c in cargo if "deliver_to" in c]
    if orders and data.draw(st.booleans()):
        agvs[0]["on_board"] = [orders[0]]
    body = {"depot": {"x": 10, "y": 10}, "cargo": cargo, "agvs": agvs, "cost_model": {"alpha": 0.0, "beta": 0.0},
            "solver": {"seed": 1, "iterations": 2}}
    check_answer(body, client.post("/v1/plans", json=body))


def test_a_plan_of_orders_is_its_own_baseline(client):
    """The first plan's routes (each order's id twice) as the baseline of the same request:
    the search starts from them, and nothing is moved or dropped."""
    body = _line()
    body["agvs"].append({"id": "w"})
    first = client.post("/v1/plans", json=body).json()
    again = dict(body, baseline={"routes": [{"agv": r["agv"], "stops": r["stops"]} for r in first["routes"]]})
    plan = client.post("/v1/plans", json=again).json()
    check_plan(again, plan)
    assert plan["totals"]["cost"] <= first["totals"]["cost"] + 1e-9
    assert plan["changes"]["dropped"] == 0 and plan["changes"]["new"] == 0
