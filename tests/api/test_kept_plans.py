"""Kept plans (issue 23): every plan is kept a day, readable at GET /v1/plans/{id}, and a
later request names it as its baseline."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from tests.conftest import tiny_request
from tests.recompute import check_plan


def _fleet() -> dict:
    body = tiny_request(iterations=3, seed=2)
    body["agvs"] = [{"id": "a1"}, {"id": "a2", "capacity": {"items": 2}}]
    return body


def test_a_plan_is_kept_and_names_the_baseline_of_the_next(client):
    first = client.post("/v1/plans", json=_fleet()).json()
    kept = client.get(f"/v1/plans/{first['plan_id']}").json()
    assert kept["routes"] == [{"agv": r["agv"], "stops": r["stops"]} for r in first["routes"]]
    assert kept["totals"] == first["totals"]
    again = {**_fleet(), "baseline": {"plan_id": first["plan_id"]}}
    plan = client.post("/v1/plans", json=again).json()
    check_plan(again, plan)
    assert plan["changes"]["new"] == 0 and plan["changes"]["dropped"] == 0


def test_a_job_s_plan_is_a_baseline_by_its_id(client):
    job_id = client.post("/v1/plan-jobs", json=_fleet()).json()["id"]
    for _ in range(200):
        if client.get(f"/v1/plan-jobs/{job_id}").json()["status"] == "succeeded":
            break
        time.sleep(0.05)
    assert client.get(f"/v1/plans/{job_id}").status_code == 200
    r = client.post("/v1/plans", json={**_fleet(), "baseline": {"plan_id": job_id}})
    assert r.status_code == 200 and "changes" in r.json()


@pytest.mark.parametrize(("baseline", "code", "field"), [
    ({"plan_id": "no-such-plan"}, "unknown_plan", "baseline.plan_id"),
    ({"plan_id": "x", "routes": []}, "validation_error", "baseline"),
    ({}, "validation_error", "baseline"),
])
def test_a_bad_baseline_by_id_is_a_422(client, baseline, code, field):
    for path in ("/v1/plans", "/v1/plan-jobs"):
        r = client.post(path, json={**_fleet(), "baseline": baseline})
        assert r.status_code == 422 and (r.json()["error"]["code"], r.json()["error"]["field"]) == (code, field)


def test_an_unknown_plan_is_404(client):
    r = client.get("/v1/plans/nope")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"


def test_tenants_keep_their_plans_to_themselves(tmp_path):
    east, west = "east-key-0123456789", "west-key-0123456789"
    settings = Settings(model_store=tmp_path / "s", warmup=False, data_dir=tmp_path / "d",
                        api_keys=f"east:{east},west:{west}")
    with TestClient(create_app(settings)) as c:
        plan_id = c.post("/v1/plans", json=_fleet(), headers={"Authorization": f"Bearer {east}"}).json()["plan_id"]
        assert c.get(f"/v1/plans/{plan_id}", headers={"Authorization": f"Bearer {east}"}).status_code == 200
        assert c.get(f"/v1/plans/{plan_id}", headers={"Authorization": f"Bearer {west}"}).status_code == 404
        r = c.post("/v1/plans", json={**_fleet(), "baseline": {"plan_id": plan_id}},
                   headers={"Authorization": f"Bearer {west}"})
        assert r.status_code == 422 and r.json()["error"]["code"] == "unknown_plan"
