"""POST /v1/plans: round trips that recompute, and a 4xx naming the field for bad input."""

from __future__ import annotations

import copy
import json

import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from service.domain.schemas import PlanRequest
from service.instances import tsp_coords, tsp_request, warehouse_request
from service.planning import planner as planner_module
from service.planning.planner import Planner, converge_patience
from tests.conftest import tiny_request
from tests.recompute import check_plan


def test_round_trip_recomputes(client, request_body):
    """A tiny two-level warehouse plan: valid, cheapest paths, figures that recompute."""
    r = client.post("/v1/plans", json=request_body)
    assert r.status_code == 200, r.text
    body = r.json()
    check_plan(request_body, body)
    assert body["model"] is None and body["solver"]["heuristic"] == "expert"
    assert body["solver"]["seed"] == 7


def test_plan_is_optimal_on_the_tiny_warehouse(client, request_body):
    """Four stops: the colony must find the brute-force optimum."""
    import itertools

    from service.domain.problem import build_problem
    from service.domain.schemas import PlanRequest

    c = build_problem(PlanRequest.model_validate(request_body)).cost
    best = min(sum(c[a, b] for a, b in zip((0, *p), (*p, 0))) for p in itertools.permutations(range(1, 5)))
    assert client.post("/v1/plans", json=request_body).json()["totals"]["cost"] == pytest.approx(best)


def test_seed_reproduces_the_plan(client, request_body):
    a, b = (client.post("/v1/plans", json=request_body).json() for _ in range(2))
    assert a["routes"] == b["routes"] and a["plan_id"] != b["plan_id"]


def test_the_report_says_what_stopped_the_search(client, request_body):
    """Iteration cap, convergence, time limit, or nothing to search: two cargo are enumerated."""
    assert client.post("/v1/plans", json=request_body).json()["solver"]["stopped_by"] == "iterations"
    timed = copy.deepcopy(request_body)
    timed["solver"] = {"time_limit_ms": 1000, "seed": 1}
    body = client.post("/v1/plans", json=timed).json()
    assert body["solver"]["stopped_by"] == "converged" and body["solver"]["elapsed_ms"] < 500
    timed["solver"] = {"time_limit_ms": 50, "seed": 1, "stop_when_converged": False}
    assert client.post("/v1/plans", json=timed).json()["solver"]["stopped_by"] == "time_limit"
    small = copy.deepcopy(request_body)
    small["cargo"] = small["cargo"][:2]
    small["solver"] = {"time_limit_ms": 500}
    body = client.post("/v1/plans", json=small).json()
    assert body["solver"]["stopped_by"] == "exact" and body["solver"]["iterations"] == 0
    check_plan(small, body)


def test_only_searches_to_the_limit_use_lin_kernighan(settings, request_body):
    """Converging searches stop at their first plateau, which the deep moves reach no
    sooner; a search that runs to its time limit or its iterations gets them."""
    planner = Planner(settings)
    request = PlanRequest.model_validate(request_body)
    assert not planner._params(request, 10, None, converging=True).lin_kernighan
    assert planner._params(request, 10, None, converging=False).lin_kernighan


def test_convergence_patience_grows_with_the_stops_and_asymmetry(monkeypatch):
    """At least converge_iterations without a better plan, and one more per
    converge_stops_per_iteration stops beyond (500 cargo lost 0.03 points at 4); asymmetric
    costs, with fewer moves, get the longer rule."""
    s = Settings(warmup=False)
    assert [converge_patience(4, n, 85) for n in (11, 201, 501, 1001)] == [4, 4, 6, 12]
    seen = []

    class Seen(planner_module.NoImprovement):
        def __init__(self, iterations, share, *args, **kwargs):
            seen.append((iterations, share))
            super().__init__(iterations, share, *args, **kwargs)

    monkeypatch.setattr(planner_module, "NoImprovement", Seen)
    planner = Planner(s)
    planner.plan(PlanRequest.model_validate(tsp_request(tsp_coords(500, 1), solver={"seed": 1, "time_limit_ms": 100})))
    one_way = warehouse_request(30, seed=5, levels=2, aisles=6, slots=12, one_way=True,
                                solver={"seed": 1, "time_limit_ms": 100})
    planner.plan(PlanRequest.model_validate(one_way))
    assert seen == [(6, s.converge_share), (s.converge_iterations_asymmetric, s.converge_share_asymmetric)]


def test_warehouse_100_cargo_4_levels(client):
    """The issue's acceptance case: 100 cargo on 4 levels, within the time limit."""
    req = warehouse_request(100, seed=11, levels=4, solver={"time_limit_ms": 1500, "seed": 1})
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 200, r.text
    body = r.json()
    check_plan(req, body)
    assert body["solver"]["elapsed_ms"] <= 1.1 * 1500, body["solver"]
    assert body["totals"]["congestion"] > 0


def test_one_way_warehouse_recomputes(client):
    req = warehouse_request(40, seed=5, levels=2, aisles=6, slots=12, one_way=True,
                            solver={"time_limit_ms": 500, "seed": 2})
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 200, r.text
    check_plan(req, r.json())


def test_euclidean_tsp_200(client):
    """A 200-city euclidean TSP: a valid tour within the time limit."""
    req = tsp_request(tsp_coords(200, 3), solver={"time_limit_ms": 1500, "seed": 1})
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 200, r.text
    body = r.json()
    check_plan(req, body)
    assert body["solver"]["elapsed_ms"] <= 1.1 * 1500
    assert body["routes"][0]["legs"][0]["path"] is None


def test_manhattan_metric(client):
    req = {"depot": {"x": 0, "y": 0, "z": 0}, "metric": "manhattan",
           "cargo": [{"id": i, "x": i % 5, "y": i // 5, "z": i % 3, "special": 1 + i % 2} for i in range(1, 30)],
           "solver": {"iterations": 10, "seed": 0}}
    r = client.post("/v1/plans", json=req)
    assert r.status_code == 200, r.text
    check_plan(req, r.json())


def _mut(path: str, value):
    """A mutation that sets body[path] (dotted, with [i]) to value."""
    def apply(body):
        keys = path.replace("[", ".").replace("]", "").split(".")
        obj = body
        for k in keys[:-1]:
            obj = obj[int(k)] if k.isdigit() else obj[k]
        last = keys[-1]
        obj[int(last) if last.isdigit() else last] = value
    return apply


BAD = [
    # (name, mutation, status, code, field)
    ("wrong type", _mut("cargo[0].weight", "heavy"), 422, "validation_error", "cargo[0].weight"),
    ("unknown cargo field", _mut("cargo[0].colour", "red"), 422, "validation_error", "cargo[0].colour"),
    ("duplicate node", lambda b: b["warehouse"]["nodes"].append({"id": "b", "x": 0, "y": 0}), 422, "duplicate_node", "warehouse.nodes[8].id"),
    ("unknown depot", _mut("depot", "nowhere"), 422, "unknown_node", "depot"),
    ("unknown cargo node", _mut("cargo[2].node", "nowhere"), 422, "unknown_node", "cargo[2].node"),
    ("edge to unknown node", _mut("warehouse.edges[3].target", "zz"), 422, "unknown_node", "warehouse.edges[3].target"),
    ("negative length", _mut("warehouse.edges[0].length", -1), 422, "validation_error", "warehouse.edges[0].length"),
    ("negative traffic", _mut("warehouse.edges[1].traffic", -0.5), 422, "validation_error", "warehouse.edges[1].traffic"),
    ("zero capacity", _mut("warehouse.edges[1].capacity", 0), 422, "validation_error", "warehouse.edges[1].capacity"),
    ("negative capacity", _mut("warehouse.edges[1].capacity", -3), 422, "validation_error", "warehouse.edges[1].capacity"),
    ("duplicate cargo", lambda b: b["cargo"].append({"id": "p2", "node": "b"}), 422, "duplicate_cargo", "cargo[4].id"),
    ("empty cargo", _mut("cargo", []), 422, "validation_error", "cargo"),
    ("unreachable cargo", lambda b: (b["warehouse"]["nodes"].append({"id": "i", "x": 9, "y": 9}),
                                     b["cargo"].append({"id": "q", "node": "i"})), 422, "unreachable", "cargo[4].node"),
    ("depot unreachable from cargo", lambda b: (b["warehouse"]["nodes"].append({"id": "s", "x": 3, "y": 0}),
                                                b["warehouse"]["edges"].append({"source": "c", "target": "s", "directed": True}),
                                                b["cargo"].append({"id": "q", "node": "s"})), 422, "unreachable", "cargo[4].node"),
    ("special zero", _mut("cargo[1].special", 0), 422, "validation_error", "cargo[1].special"),
    ("gamma zero", _mut("cost_model.gamma", 0), 422, "validation_error", "cost_model.gamma"),
    ("ants zero", _mut("solver.ants", 0), 422, "validation_error", "solver.ants"),
    ("iterations zero", _mut("solver.iterations", 0), 422, "validation_error", "solver.iterations"),
    ("unknown heuristic", _mut("solver.heuristic", "magic"), 422, "validation_error", "solver.heuristic"),
    ("cargo without position", _mut("cargo[0]", {"id": "p1"}), 422, "validation_error", "cargo[0]"),
    ("graph metric without warehouse", lambda b: (b.pop("warehouse"), b.update(metric="graph")), 422, "missing_warehouse", "warehouse"),
    ("node depot without warehouse", lambda b: b.pop("warehouse"), 422, "missing_warehouse", "depot"),
    ("point depot on a graph", _mut("depot", {"x": 0, "y": 0}), 422, "depot_not_node", "depot"),
    ("time limit too long", _mut("solver.time_limit_ms", 10**7), 422, "out_of_range", "solver.time_limit_ms"),
    ("unknown model version", _mut("solver", {"heuristic": "neural", "model_version": 42}), 422, "unknown_model_version", "solver.model_version"),
    ("neural without a model", _mut("solver", {"heuristic": "neural"}), 503, "no_model", "solver.heuristic"),
    ("lengths whose sums overflow", lambda b: [e.update(length=1e308) for e in b["warehouse"]["edges"]],
     422, "out_of_range", "warehouse.edges"),
    ("weights whose costs overflow", _mut("cargo[1].weight", 1e308), 422, "out_of_range", "cargo[1]"),
]


@pytest.mark.parametrize("metric", ["euclidean", "manhattan"])
def test_coordinates_whose_distances_overflow_are_refused(client, metric):
    """Each coordinate is finite, their distances are not (issue 21: such a request held a
    planning thread for good): 422 naming the far cargo, before any search."""
    body = {"metric": metric, "depot": {"x": 0, "y": 0},
            "cargo": [{"id": k, "x": 1e308 if k == 3 else float(k), "y": 0.0} for k in range(1, 6)]}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 422, r.text
    assert (r.json()["error"]["code"], r.json()["error"]["field"]) == ("out_of_range", "cargo[2]")


@pytest.mark.parametrize(("name", "mutate", "status", "code", "field"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_the_field(client, name, mutate, status, code, field):
    """Each bad input: its status, a machine-readable code and the offending field."""
    body = copy.deepcopy(tiny_request())
    mutate(body)
    r = client.post("/v1/plans", json=body)
    assert r.status_code == status, r.text
    err = r.json()["error"]
    assert (err["code"], err["field"]) == (code, field)
    assert err["message"]


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_are_refused(client, literal):
    """NaN and infinities (which Python's JSON parser accepts) never reach the solver."""
    text = json.dumps(tiny_request()).replace('"traffic": 10', f'"traffic": {literal}', 1)
    r = client.post("/v1/plans", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["error"]["field"] == "warehouse.edges[0].traffic"


def test_malformed_json_is_400(client):
    r = client.post("/v1/plans", content=b'{"depot": "a", "cargo": [', headers={"content-type": "application/json"})
    assert r.status_code == 400
    assert r.json()["error"]["code"] == "invalid_json"


def test_size_limits_are_413(tmp_path):
    """Over max_cargo, max_nodes or max_body_bytes: 413 naming what is too large."""
    settings = Settings(model_store=tmp_path, warmup=False, max_cargo=3, max_nodes=7, max_body_bytes=6000)
    with TestClient(create_app(settings)) as c:
        r = c.post("/v1/plans", json=tiny_request())
        assert r.status_code == 413 and r.json()["error"]["field"] == "cargo"
        body = tiny_request()
        body["cargo"] = body["cargo"][:2]
        r = c.post("/v1/plans", json=body)
        assert r.status_code == 413 and r.json()["error"]["field"] == "warehouse.nodes"
        r = c.post("/v1/plans", content=b"x" * 7000, headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["error"]["code"] == "too_large"


def test_unknown_route_is_json_404(client):
    r = client.get("/v1/nothing")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
