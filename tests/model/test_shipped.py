"""The model shipped in model_store/ loads, verifies and plans valid routes."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from service.instances import fleet_request, tsp_coords, tsp_request, warehouse_request
from service.store import ModelStore
from tests.conftest import tiny_request
from tests.recompute import check_plan

SHIPPED = Settings().model_store


def test_shipped_store_has_a_verified_default():
    store = ModelStore(SHIPPED)
    report = store.reload()
    assert not report["refused"], report["refused"]
    model = store.default()
    assert model is not None and model.ref.name == "nahaco" and model.ref.version >= 1
    assert model.manifest.metrics["val_gap_vs_expert"] < 0, "the shipped model must beat the expert"


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Settings(model_store=SHIPPED, warmup=False))) as c:
        yield c


@pytest.mark.parametrize(
    "body",
    [
        tiny_request(heuristic="neural"),
        warehouse_request(100, seed=77, levels=4, solver={"heuristic": "neural", "time_limit_ms": 1500, "seed": 3}),
        warehouse_request(60, seed=78, levels=3, aisles=8, slots=14, one_way=True,
                          solver={"heuristic": "neural", "time_limit_ms": 800, "local_search": False}),
        tsp_request(tsp_coords(150, 9), solver={"heuristic": "neural", "time_limit_ms": 800}),
        fleet_request(50, 4, seed=79, levels=3, aisles=6, slots=12,
                      solver={"heuristic": "neural", "time_limit_ms": 1000, "seed": 4}),
        {**fleet_request(40, 3, seed=80, levels=2, aisles=6, slots=10, solver={"heuristic": "neural", "iterations": 3}),
         "agvs": [{"id": "far", "start": 7, "end": 9, "capacity": {"items": 20}}, {"id": "near"}]},
    ],
    ids=["tiny", "wh100", "wh60-oneway-no-ls", "tsp150", "fleet50", "fleet-with-terminals"],
)
def test_neural_plans_are_valid(client, body):
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    check_plan(body, out)
    assert out["model"]["name"] == "nahaco" and out["solver"]["heuristic"] == "neural"


def _fleet_version() -> int:
    store = ModelStore(SHIPPED)
    store.reload()
    return max(v for v, m in store.models_of_name().items() if m.purpose == "fleet")


@pytest.mark.parametrize(
    "body",
    [
        fleet_request(50, 4, seed=81, levels=3, aisles=6, slots=12, solver={"time_limit_ms": 600, "seed": 4}),
        {**fleet_request(40, 3, seed=82, levels=2, aisles=6, slots=10, solver={"iterations": 3}),
         "agvs": [{"id": "far", "start": 7, "end": 9, "capacity": {"items": 20}}, {"id": "near"}]},
    ],
    ids=["fleet50", "fleet-with-terminals"],
)
def test_the_shipped_fleet_model_plans_valid_fleets(client, body):
    """Named by version (it is also the fleets' default while promoted), it reads the AGVs."""
    version = _fleet_version()
    body = {**body, "solver": {**body["solver"], "heuristic": "neural", "model_version": version}}
    r = client.post("/v1/plans", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    check_plan(body, out)
    assert out["model"]["version"] == version
