"""Liveness, readiness and metrics."""

from __future__ import annotations

import os
import subprocess
import sys
from types import SimpleNamespace

from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from service.planning.planner import Planner
from service.runtime import service as service_module
from service.runtime import warmup as warmup_module
from tests.conftest import tiny_request, wait_ready


def test_healthz(client):
    assert client.get("/healthz").json() == {"status": "ok"}


def test_readyz_turns_200_after_warmup(tmp_path):
    """503 may show while the kernels compile; 200 once warm, naming expert-only mode."""
    with TestClient(create_app(Settings(model_store=tmp_path / "none", warmup=True))) as c:
        body = wait_ready(c)
        assert c.get("/readyz").status_code == 200
        assert body["kernels_warm"] and body["mode"] == "expert-only" and "does not exist" in body["reason"]


def test_the_warm_heap_is_frozen(tmp_path, monkeypatch):
    """What the warm-up leaves alive (numba's compiled kernels) is frozen after its last
    plan and before the service is ready: a full collection inside a user's plan then
    scans only what plans made, not the start-up heap (110 ms on TSP1000)."""
    events = []
    recorder = SimpleNamespace(collect=service_module.gc.collect, freeze=lambda: events.append("freeze"))
    monkeypatch.setattr(service_module, "gc", recorder)
    monkeypatch.setattr(warmup_module, "gc", recorder)
    plan = Planner.plan
    monkeypatch.setattr(Planner, "plan", lambda self, *a, **k: events.append("plan") or plan(self, *a, **k))
    with TestClient(create_app(Settings(model_store=tmp_path / "none", warmup=True))) as c:
        wait_ready(c)
    assert "plan" in events and events[-1] == "freeze"


def test_the_service_keeps_numpy_off_huge_pages():
    """Importing the service turns off numpy's huge-page requests before numpy loads (a
    2,000-stop plan stalled 500 ms in the kernel's compaction with them); an operator's
    own NUMPY_MADVISE_HUGEPAGE is left alone."""
    probe = "import service, numpy._core.multiarray as m; print(m._set_madvise_hugepage(False))"
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    run = lambda env: subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,  # noqa: E731
                                     text=True, check=True).stdout.strip()
    assert run(env) == "False"
    assert run({**env, "NUMPY_MADVISE_HUGEPAGE": "1"}) == "True"


def test_readyz_503_until_warm(tmp_path):
    """Before the warm-up finishes, readiness is 503."""
    app = create_app(Settings(model_store=tmp_path, warmup=True))
    app.state.service._warm.clear()
    svc = app.state.service
    assert svc.readiness()[0] is False


def test_metrics_count_plans(client):
    client.post("/v1/plans", json=tiny_request())
    bad = tiny_request()
    bad["depot"] = "zz"
    client.post("/v1/plans", json=bad)
    text = client.get("/metrics").text
    assert 'nahaco_plan_requests_total{status="200"} 1.0' in text
    assert 'nahaco_plan_requests_total{status="422"} 1.0' in text
    assert "nahaco_plan_latency_seconds_count 1.0" in text
    assert "nahaco_plan_stops_sum 4.0" in text
    assert "nahaco_pool_queue_depth 0.0" in text


def test_planning_does_not_block_the_event_loop(client):
    """While a plan runs on the pool, liveness still answers at once."""
    import threading
    import time

    body = tiny_request()
    body["solver"] = {"time_limit_ms": 1500, "seed": 1, "stop_when_converged": False}
    done = threading.Event()
    t = threading.Thread(target=lambda: (client.post("/v1/plans", json=body), done.set()))
    t.start()
    time.sleep(0.3)
    start = time.perf_counter()
    assert client.get("/healthz").status_code == 200
    assert time.perf_counter() - start < 0.5 and not done.is_set()
    t.join()
