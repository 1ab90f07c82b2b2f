"""The picture of a plan: parsed back as XML, it holds what the plan holds."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from service.config import Settings
from service.domain.schemas import PlanRequest
from service.instances import fleet_request, tsp_coords, tsp_request
from service.planning.planner import Planner
from service.planning.view import render
from tests.conftest import tiny_request

NS = {"s": "http://www.w3.org/2000/svg"}


@pytest.fixture(scope="module")
def fleet_plan():
    body = fleet_request(40, 3, seed=5, levels=4, aisles=6, slots=10, solver={"iterations": 3, "seed": 2})
    req = PlanRequest.model_validate(body)
    return req, Planner(Settings(warmup=False)).plan(req)


def _tree(svg: str) -> ET.Element:
    return ET.fromstring(svg)


def test_one_panel_per_level_one_path_per_route_and_numbered_stops(fleet_plan):
    req, resp = fleet_plan
    root = _tree(render(req, resp))
    assert len(root.findall(".//s:rect[@class='level']", NS)) == 4
    routes = root.findall(".//s:path[@class='route']", NS)
    assert [p.get("data-agv") for p in routes] == [str(r.agv) for r in resp.routes]
    assert len({p.get("stroke") for p in routes}) == len(routes)  # a colour each
    assert len(root.findall(".//s:circle[@class='stop']", NS)) == sum(len(r.stops) for r in resp.routes)
    assert root.findall(".//s:rect[@class='lift']", NS)
    assert root.findall(".//s:path[@class='direction']", NS)
    assert float(root.get("data-cost")) == pytest.approx(resp.totals.cost, rel=1e-6)
    text = " ".join(t.text or "" for t in root.iter(f"{{{NS['s']}}}text"))
    assert f"cost {resp.totals.cost:.2f}" in text and all(f"AGV {r.agv}:" in text for r in resp.routes)


def test_edges_are_shaded_by_the_plan_s_utilisation(fleet_plan):
    req, resp = fleet_plan
    root = _tree(render(req, resp))
    utilisation = [float(e.get("data-utilisation")) for e in root.findall(".//s:line[@class='edge']", NS)]
    assert max(utilisation) == pytest.approx(resp.totals.max_utilisation, rel=1e-3) or max(
        utilisation) <= resp.totals.max_utilisation + 1e-3  # lifts carry the peak and are drawn as marks


def test_same_plan_same_picture(fleet_plan):
    req, resp = fleet_plan
    assert render(req, resp) == render(req, resp)


@pytest.mark.parametrize("body", [tsp_request(tsp_coords(30, 2), solver={"iterations": 2, "seed": 1}),
                                  {"metric": "matrix", "matrix": {"distance": [[0, 2, 3], [2, 0, 4], [3, 4, 0]]},
                                   "cargo": [{"id": "a"}, {"id": "b"}]}],
                         ids=["plane", "matrix"])
def test_plans_without_a_graph_are_drawn_in_the_plane(body):
    req = PlanRequest.model_validate(body)
    resp = Planner(Settings(warmup=False)).plan(req)
    root = _tree(render(req, resp))
    assert len(root.findall(".//s:path[@class='route']", NS)) == 1
    assert len(root.findall(".//s:circle[@class='stop']", NS)) == len(body["cargo"])


def test_accept_svg_returns_the_picture(client):
    r = client.post("/v1/plans", json=tiny_request(), headers={"Accept": "image/svg+xml"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml")
    assert _tree(r.text).get("data-routes") == "1"
    bad = tiny_request()
    bad["depot"] = "nowhere"
    r = client.post("/v1/plans", json=bad, headers={"Accept": "image/svg+xml"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "depot"  # errors stay JSON


def test_a_job_s_picture(client):
    import time

    job_id = client.post("/v1/plan-jobs", json=tiny_request()).json()["id"]
    for _ in range(200):
        if client.get(f"/v1/plan-jobs/{job_id}").json()["status"] == "succeeded":
            break
        time.sleep(0.05)
    r = client.get(f"/v1/plan-jobs/{job_id}/view.svg")
    assert r.status_code == 200 and _tree(r.text).get("data-plan-id") == job_id
    assert client.get("/v1/plan-jobs/none/view.svg").status_code == 404


def test_the_page_is_served_and_self_contained(client):
    r = client.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "http://" not in r.text and "https://" not in r.text  # nothing from elsewhere: works offline
    assert 'id="plan"' in r.text and "/v1/plans" in r.text


def test_cli_writes_the_picture(tmp_path):
    import json

    from service.__main__ import main

    (tmp_path / "req.json").write_text(json.dumps(tiny_request()))
    assert main(["plan", str(tmp_path / "req.json"), "--svg", str(tmp_path / "plan.svg")]) == 0
    assert _tree((tmp_path / "plan.svg").read_text()).get("data-routes") == "1"


@pytest.mark.parametrize("graph", [True, False], ids=["graph", "plane"])
def test_a_plan_with_a_clock_has_a_timeline_per_agv(graph):
    """One row per route on a shared axis to the makespan: a drive before each visit and
    after the last, a service span per visit with a service time; none without a clock."""
    if graph:
        body = fleet_request(20, 3, seed=5, levels=2, aisles=4, slots=8, solver={"iterations": 3, "seed": 2})
    else:
        body = tsp_request(tsp_coords(12, 3))
        body["solver"] = {"iterations": 3, "seed": 2}
    plain = PlanRequest.model_validate(body)
    assert _tree(render(plain, Planner(Settings(warmup=False)).plan(plain))).find(".//s:g[@class='timeline']", NS) is None
    body.setdefault("cost_model", {})["service_time"] = 2.0
    req = PlanRequest.model_validate(body)
    plan = Planner(Settings(warmup=False)).plan(req)
    tree = _tree(render(req, plan))
    (line,) = tree.findall(".//s:g[@class='timeline']", NS)
    for route in plan.routes:
        rects = [r for r in line.findall("s:rect", NS) if r.get("data-agv") == str(route.agv)]
        assert sum(r.get("class") == "service" for r in rects) == len(route.visits)
        assert sum(r.get("class") == "drive" for r in rects) == len(route.legs)
        right = max(float(r.get("x")) + float(r.get("width")) for r in rects)
        assert right <= float(tree.get("width")) - 28 + 0.1
    assert f"makespan {plan.totals.makespan:.1f}" in tree.find(".//s:text[@class='totals']", NS).text


def test_the_timeline_brackets_each_served_cargo_s_window():
    """Windows are brackets under their AGV's row, from ready to due; a waiting AGV's wait
    is drawn where it waits."""
    body = {"depot": {"x": 0, "y": 0}, "solver": {"iterations": 3, "seed": 2},
            "cargo": [{"id": c, "x": 10.0 * (k + 1), "y": 0.0} for k, c in enumerate("abc")]}
    body["cargo"][0]["window"] = {"ready": 100.0, "due": 150.0}
    body["cargo"][1]["window"] = {"ready": 5.0}
    req = PlanRequest.model_validate(body)
    plan = Planner(Settings(warmup=False)).plan(req)
    tree = _tree(render(req, plan))
    brackets = tree.findall(".//s:g[@class='timeline']/s:path[@class='window']", NS)
    assert sorted(b.get("data-cargo") for b in brackets) == ["a", "b"]
    assert tree.findall(".//s:g[@class='timeline']/s:rect[@class='wait']", NS)


def test_the_header_s_totals_and_key_are_on_two_lines(fleet_plan):
    req, plan = fleet_plan
    tree = _tree(render(req, plan))
    totals, key = tree.find(".//s:text[@class='totals']", NS), tree.find(".//s:text[@class='key']", NS)
    assert float(key.get("y")) - float(totals.get("y")) >= 12


def test_a_transport_order_s_drop_is_drawn_where_it_is_dropped(client):
    """Picks are circles at the cargo's node, drops squares at its deliver_to; the drop's
    window is bracketed on the timeline."""
    body = tiny_request()
    body["agvs"] = [{"id": "x"}]
    body["cargo"][0].update(deliver_to="h", deliver_window={"due": 500})
    req = PlanRequest.model_validate(body)
    resp = Planner(Settings(warmup=False)).plan(req)
    root = _tree(render(req, resp))
    assert len(root.findall(".//s:rect[@class='stop drop']", NS)) == 1
    assert len(root.findall(".//s:circle[@class='stop']", NS)) == len(body["cargo"])
    assert [w.get("data-cargo") for w in root.findall(".//s:path[@class='window']", NS)] == ["p1"]


def test_a_carried_order_s_one_stop_is_drawn_as_its_drop(client):
    body = tiny_request()
    body["agvs"] = [{"id": "x", "on_board": ["p1"]}]
    body["cargo"][0]["deliver_to"] = "h"
    req = PlanRequest.model_validate(body)
    root = _tree(render(req, Planner(Settings(warmup=False)).plan(req)))
    assert len(root.findall(".//s:rect[@class='stop drop']", NS)) == 1
    assert len(root.findall(".//s:circle[@class='stop']", NS)) == len(body["cargo"]) - 1
