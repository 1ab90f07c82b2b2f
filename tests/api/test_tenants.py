"""Optional API keys (NAHACO_API_KEYS, issue 21): each key a tenant, whose jobs and
Idempotency-Keys the other tenants cannot see."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from tests.conftest import tiny_request

EAST, WEST = "east-key-0123456789", "west-key-0123456789"


@pytest.fixture
def client(tmp_path):
    settings = Settings(model_store=tmp_path / "store", warmup=False, data_dir=tmp_path / "data",
                        api_keys=f"wms-east:{EAST}, wms-west:{WEST}")
    with TestClient(create_app(settings)) as c:
        yield c


def _as(key: str, **headers) -> dict:
    return {"Authorization": f"Bearer {key}", **headers}


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer wrong-key-0123456789"},
                                     {"Authorization": EAST}, {"Authorization": f"Basic {EAST}"}])
def test_plans_and_jobs_need_a_valid_key(client, headers):
    for path in ("/v1/plans", "/v1/plan-jobs"):
        r = client.post(path, json=tiny_request(), headers=headers)
        assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized"
        assert r.headers["WWW-Authenticate"] == "Bearer"
    assert client.get("/v1/plan-jobs/any", headers=headers).status_code == 401
    assert client.get("/healthz").status_code == 200  # probes need no key


def test_a_tenant_sees_only_its_own_jobs(client):
    job_id = client.post("/v1/plan-jobs", json=tiny_request(), headers=_as(EAST)).json()["id"]
    assert client.get(f"/v1/plan-jobs/{job_id}", headers=_as(EAST)).status_code == 200
    for method, path in (("GET", ""), ("POST", "/cancel"), ("GET", "/events"), ("GET", "/view.svg")):
        r = client.request(method, f"/v1/plan-jobs/{job_id}{path}", headers=_as(WEST))
        assert r.status_code == 404 and r.json()["error"]["code"] == "not_found", (method, path)
    assert client.post("/v1/plans", json=tiny_request(), headers=_as(WEST)).status_code == 200


def test_idempotency_keys_are_scoped_by_tenant(client):
    east = client.post("/v1/plan-jobs", json=tiny_request(), headers=_as(EAST, **{"Idempotency-Key": "wave-1"}))
    west = client.post("/v1/plan-jobs", json=tiny_request(), headers=_as(WEST, **{"Idempotency-Key": "wave-1"}))
    assert east.status_code == west.status_code == 202
    assert east.json()["id"] != west.json()["id"] and "Idempotent-Replayed" not in west.headers
    again = client.post("/v1/plan-jobs", json=tiny_request(), headers=_as(EAST, **{"Idempotency-Key": "wave-1"}))
    assert again.json()["id"] == east.json()["id"] and again.headers["Idempotent-Replayed"] == "true"


def test_api_keys_must_be_pairs_of_a_tenant_and_a_long_key():
    with pytest.raises(ValueError, match="tenant:key pairs"):
        Settings(api_keys="just-a-key-without-tenant")
    with pytest.raises(ValueError, match="at least 16"):
        Settings(api_keys="east:short")
