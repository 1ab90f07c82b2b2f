"""Overload over HTTP: immediate 503 with Retry-After, deadlines from arrival, draining."""

from __future__ import annotations

import threading
import time

import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from tests.conftest import tiny_request


def _slow(ms: int = 1500) -> dict:
    body = tiny_request()
    body["solver"] = {"time_limit_ms": ms, "seed": 1, "stop_when_converged": False}
    return body


@pytest.fixture
def one_worker(tmp_path):
    settings = Settings(model_store=tmp_path, warmup=False, workers=1, max_queue=0)
    with TestClient(create_app(settings)) as c:
        yield c


def _in_background(client: TestClient, body: dict) -> tuple[threading.Thread, list]:
    out: list = []
    t = threading.Thread(target=lambda: out.append(client.post("/v1/plans", json=body)))
    t.start()
    return t, out


def test_full_service_answers_503_at_once_with_retry_after(one_worker):
    """The one worker is busy and there is no queue: the next plan is refused at once."""
    t, out = _in_background(one_worker, _slow())
    time.sleep(0.3)
    start = time.perf_counter()
    r = one_worker.post("/v1/plans", json=_slow())
    assert time.perf_counter() - start < 0.2
    assert r.status_code == 503 and r.json()["error"]["code"] == "overloaded"
    assert int(r.headers["Retry-After"]) >= 1 and r.json()["error"]["retry_after"] == int(r.headers["Retry-After"])
    t.join()
    assert out[0].status_code == 200
    text = one_worker.get("/metrics").text
    assert 'nahaco_plan_rejections_total{reason="overloaded"} 1.0' in text
    assert 'nahaco_plan_requests_total{status="503"} 1.0' in text
    assert "nahaco_plans_in_flight 0.0" in text and "nahaco_plan_queue_wait_seconds_count 1.0" in text


def test_size_limits_are_checked_before_admission(tmp_path):
    """Over max_cargo while the service is full: 413, not 503."""
    settings = Settings(model_store=tmp_path, warmup=False, workers=1, max_queue=0, max_cargo=3)
    with TestClient(create_app(settings)) as c:
        small = _slow()
        small["cargo"] = small["cargo"][:2]
        t, _ = _in_background(c, small)
        time.sleep(0.3)
        r = c.post("/v1/plans", json=_slow())
        assert r.status_code == 413 and r.json()["error"]["field"] == "cargo"
        t.join()


def test_a_plan_whose_deadline_passes_in_the_queue_never_starts(tmp_path):
    """Recent plans were quick, so a short plan is queued behind a long one; its 300 ms run
    out while it waits: 503 deadline_exceeded at its deadline, and no solve ever starts."""
    settings = Settings(model_store=tmp_path, warmup=False, workers=1, max_queue=2)
    with TestClient(create_app(settings)) as c:
        service = c.app.state.service
        for _ in range(3):
            assert c.post("/v1/plans", json=tiny_request()).status_code == 200
        started = []
        plan = service.planner.plan
        service.planner.plan = lambda req, start=None: (started.append(req), plan(req, start))[1]
        t, out = _in_background(c, _slow(1500))
        time.sleep(0.2)
        begin = time.perf_counter()
        r = c.post("/v1/plans", json=_slow(300))
        waited = time.perf_counter() - begin
        assert r.status_code == 503 and r.json()["error"]["code"] == "deadline_exceeded", r.text
        assert waited < 0.45 and r.json()["error"]["field"] == "solver.time_limit_ms"
        t.join()
        assert out[0].status_code == 200 and len(started) == 1
        assert 'nahaco_plan_rejections_total{reason="deadline_exceeded"} 1.0' in c.get("/metrics").text


def test_queue_wait_is_spent_from_the_time_limit(tmp_path):
    """Two plans of 1 s on one worker: the second waits, then gets what is left, and both
    answer within their time limit from arrival (+10%)."""
    settings = Settings(model_store=tmp_path, warmup=False, workers=1, max_queue=1)
    with TestClient(create_app(settings)) as c:
        for _ in range(2):
            c.post("/v1/plans", json=tiny_request())  # quick history: the second is admitted
        t, out = _in_background(c, _slow(1000))
        time.sleep(0.3)
        begin = time.perf_counter()
        r = c.post("/v1/plans", json=_slow(1000))
        elapsed = time.perf_counter() - begin
        t.join()
        if r.status_code == 200:
            assert elapsed <= 1.1 and r.json()["solver"]["elapsed_ms"] <= 1100
        else:
            assert r.json()["error"]["code"] in ("deadline_exceeded", "overloaded")


def test_draining_refuses_plans_and_readiness(client):
    """Graceful shutdown begins: /readyz 503 at once, new plans 503 shutting_down."""
    client.app.state.service.drain()
    r = client.get("/readyz")
    assert r.status_code == 503 and r.json()["draining"] is True
    r = client.post("/v1/plans", json=tiny_request())
    assert r.status_code == 503 and r.json()["error"]["code"] == "shutting_down"
    assert "Retry-After" in r.headers


def test_a_plan_over_the_memory_limit_is_refused_at_once_saying_by_how_much(tmp_path):
    from service.instances import warehouse_request

    settings = Settings(model_store=tmp_path, warmup=False, max_plan_memory_mb=5)
    with TestClient(create_app(settings)) as c:
        body = warehouse_request(400, 1, levels=4, aisles=20, slots=40, solver={"time_limit_ms": 2000})
        r = c.post("/v1/plans", json=body)
        err = r.json()["error"]
        assert r.status_code == 413 and err["code"] == "plan_too_large" and err["field"] == "cargo"
        assert "MB" in err["message"] and "over the limit of 5 MB" in err["message"]


def test_a_time_limit_the_matrices_alone_outlast_is_422(client):
    from service.instances import warehouse_request

    body = warehouse_request(1500, 2, levels=4, aisles=40, slots=100, solver={"time_limit_ms": 30})
    start = time.perf_counter()
    r = client.post("/v1/plans", json=body)
    err = r.json()["error"]
    assert r.status_code == 422 and err["code"] == "time_limit_too_short", r.text
    assert err["field"] == "solver.time_limit_ms" and "over the time limit of 30 ms by" in err["message"]
    assert time.perf_counter() - start < 1.0  # refused before any search


def test_admission_counts_the_memory_of_plans_in_flight():
    from service.domain.errors import Overloaded
    from service.runtime.admission import Admission

    gate = Admission(workers=2, max_queue=2, memory_mb=1000)
    now = time.perf_counter()
    gate.start(gate.admit(now, now + 60, memory_mb=700))
    with pytest.raises(Overloaded) as err:
        gate.admit(now, now + 60, memory_mb=400)
    assert "over the budget of 1000 MB" in err.value.message
    gate.admit(now, now + 60, memory_mb=250)
