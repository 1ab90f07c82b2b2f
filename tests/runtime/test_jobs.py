"""Plan jobs on the SQLite store: lifecycle, best plan so far, cancel, restarts,
Idempotency-Key, signed webhooks with retries, server-sent events."""

from __future__ import annotations

import base64
import json
import os
import threading
import time
from http.server import BaseHTTPRequestHandler, HTTPServer

import pytest
from fastapi.testclient import TestClient
from standardwebhooks import Webhook

from service.api.app import create_app
from service.config import Settings
from service.runtime.jobstore import SqliteJobStore
from tests.conftest import tiny_request
from tests.recompute import check_plan

SECRET = "whsec_" + base64.b64encode(b"0123456789abcdef0123456789abcdef").decode()


def _settings(tmp_path, **kw) -> Settings:
    """Webhooks may reach this machine's receivers (loopback), and nothing else private."""
    kw.setdefault("webhook_allow", "127.0.0.1/32")
    return Settings(model_store=tmp_path / "store", warmup=False, data_dir=tmp_path / "data",
                    job_progress_s=0.1, **kw)


@pytest.fixture
def jobs_client(tmp_path):
    with TestClient(create_app(_settings(tmp_path))) as c:
        yield c


def _slow(ms: int = 3000, **solver) -> dict:
    body = tiny_request()
    body["solver"] = {"time_limit_ms": ms, "seed": 1, "stop_when_converged": False, **solver}
    return body


def _wait(client, job_id, until, seconds=20.0) -> dict:
    deadline = time.time() + seconds
    while True:
        job = client.get(f"/v1/plan-jobs/{job_id}").json()
        if until(job) or time.time() > deadline:
            return job
        time.sleep(0.05)


def test_submit_answers_202_with_location_and_the_job_plans(jobs_client):
    body = tiny_request()
    r = jobs_client.post("/v1/plan-jobs", json=body)
    assert r.status_code == 202 and r.json()["status"] == "queued"
    job_id = r.json()["id"]
    assert r.headers["Location"] == f"/v1/plan-jobs/{job_id}"
    job = _wait(jobs_client, job_id, lambda j: j["status"] == "succeeded")
    assert job["status"] == "succeeded" and job["result"]["plan_id"] == job_id and job["error"] is None
    assert job["created"] <= job["started"] <= job["finished"]
    check_plan(body, job["result"])


def test_the_best_plan_so_far_while_running_then_cancel_within_a_second(jobs_client):
    r = jobs_client.post("/v1/plan-jobs", json=_slow(10_000))
    job_id = r.json()["id"]
    running = _wait(jobs_client, job_id, lambda j: j["status"] == "running" and j["result"] is not None)
    assert running["result"]["solver"]["stopped_by"] == "running" and running["progress"]["iterations"] >= 1
    check_plan(tiny_request(), running["result"])
    start = time.perf_counter()
    cancelled = jobs_client.post(f"/v1/plan-jobs/{job_id}/cancel").json()
    assert time.perf_counter() - start < 1.0
    assert cancelled["status"] == "cancelled" and cancelled["result"]["solver"]["stopped_by"] == "cancelled"
    assert cancelled["result"]["totals"]["cost"] <= running["result"]["totals"]["cost"] + 1e-9
    assert jobs_client.post(f"/v1/plan-jobs/{job_id}/cancel").json()["status"] == "cancelled"  # idempotent


def test_a_queued_job_cancelled_never_starts(tmp_path):
    with TestClient(create_app(_settings(tmp_path, workers=1))) as c:
        first = c.post("/v1/plan-jobs", json=_slow(1500)).json()["id"]
        _wait(c, first, lambda j: j["status"] == "running")
        second = c.post("/v1/plan-jobs", json=_slow(1500)).json()["id"]
        job = c.post(f"/v1/plan-jobs/{second}/cancel").json()
        assert job["status"] == "cancelled" and job["started"] is None and job["result"] is None
        assert _wait(c, first, lambda j: j["status"] == "succeeded")["status"] == "succeeded"


def test_unknown_job_is_404(jobs_client):
    r = jobs_client.get("/v1/plan-jobs/nope")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
    assert jobs_client.post("/v1/plan-jobs/nope/cancel").status_code == 404


def test_jobs_survive_a_restart(tmp_path):
    """A finished job keeps its result; one left running by a stopped process is taken up
    again; one interrupted too often fails as interrupted, saying so."""
    settings = _settings(tmp_path)
    with TestClient(create_app(settings)) as c:
        done = c.post("/v1/plan-jobs", json=tiny_request()).json()["id"]
        _wait(c, done, lambda j: j["status"] == "succeeded")
    store = SqliteJobStore(settings.data_dir / "jobs.sqlite3")
    request = json.loads(json.dumps(tiny_request()))
    for job_id, attempts in (("left-running", 1), ("worn-out", 3)):
        store.create({"id": job_id, "status": "running", "created": time.time(), "started": time.time(),
                      "request": request, "attempts": attempts, "worker": "a-dead-process"})
    store.close()
    with TestClient(create_app(settings)) as c:
        assert c.get(f"/v1/plan-jobs/{done}").json()["result"]["plan_id"] == done
        again = _wait(c, "left-running", lambda j: j["status"] == "succeeded")
        assert again["status"] == "succeeded" and again["result"] is not None
        worn = c.get("/v1/plan-jobs/worn-out").json()
        assert worn["status"] == "failed" and worn["error"]["code"] == "interrupted"


def test_idempotency_key_on_jobs(jobs_client):
    """Same key, same body (however spaced): the first answer again, and one job; another
    body: 422."""
    body = tiny_request()
    a = jobs_client.post("/v1/plan-jobs", json=body, headers={"Idempotency-Key": "wave-17"})
    spaced = json.dumps(body, indent=3).encode()
    b = jobs_client.post("/v1/plan-jobs", content=spaced,
                         headers={"Idempotency-Key": "wave-17", "content-type": "application/json"})
    assert a.status_code == b.status_code == 202 and a.json() == b.json()
    assert b.headers["Idempotent-Replayed"] == "true" and b.headers["Location"] == a.headers["Location"]
    assert jobs_client.app.state.service.jobs.store.count() == 1
    other = tiny_request()
    other["cargo"] = other["cargo"][:3]
    r = jobs_client.post("/v1/plan-jobs", json=other, headers={"Idempotency-Key": "wave-17"})
    assert r.status_code == 422 and r.json()["error"]["field"] == "Idempotency-Key"


def test_idempotency_key_on_plans_replays_and_409s_while_running(jobs_client):
    body = _slow(1200)
    out: list = []
    t = threading.Thread(target=lambda: out.append(
        jobs_client.post("/v1/plans", json=body, headers={"Idempotency-Key": "pick-9"})))
    t.start()
    time.sleep(0.4)
    r = jobs_client.post("/v1/plans", json=body, headers={"Idempotency-Key": "pick-9"})
    assert r.status_code == 409 and r.json()["error"]["code"] == "idempotency_key_in_use"
    t.join()
    first = out[0]
    assert first.status_code == 200
    again = jobs_client.post("/v1/plans", json=body, headers={"Idempotency-Key": "pick-9"})
    assert again.status_code == 200 and again.json()["plan_id"] == first.json()["plan_id"]


class _Receiver:
    """A local webhook receiver that answers from a list of statuses, then 200."""

    def __init__(self, statuses: list[int]):
        self.statuses = list(statuses)
        self.calls: list[tuple[dict, bytes]] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 - http.server's name
                body = self.rfile.read(int(self.headers["content-length"]))
                outer.calls.append((dict(self.headers), body))
                self.send_response(outer.statuses.pop(0) if outer.statuses else 200)
                self.end_headers()

            def log_message(self, *args):
                pass

        self.server = HTTPServer(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.server.server_port}/hooks/nahaco"

    def close(self):
        self.server.shutdown()


@pytest.mark.parametrize("statuses", [[], [500, 503]], ids=["delivered", "after-two-errors"])
def test_webhook_is_signed_and_retried(jobs_client, statuses):
    receiver = _Receiver(statuses)
    try:
        body = tiny_request()
        body["callback"] = {"url": receiver.url, "secret": SECRET}
        job_id = jobs_client.post("/v1/plan-jobs", json=body).json()["id"]
        job = _wait(jobs_client, job_id, lambda j: (j["webhook"] or {}).get("delivered"))
        assert job["webhook"]["attempts"] == len(statuses) + 1 and job["webhook"]["last_status"] == 200
        headers, payload = receiver.calls[-1]
        lower = {k.lower(): v for k, v in headers.items()}
        event = Webhook(SECRET).verify(payload, {k: lower[k] for k in ("webhook-id", "webhook-timestamp",
                                                                          "webhook-signature")})
        assert event["type"] == "plan_job.succeeded" and event["data"]["id"] == job_id
        assert event["data"]["result"]["totals"]["cost"] == job["result"]["totals"]["cost"]
    finally:
        receiver.close()


def test_callbacks_need_a_valid_secret(jobs_client, tmp_path):
    body = tiny_request()
    body["callback"] = {"url": "http://127.0.0.1:9/x"}
    r = jobs_client.post("/v1/plan-jobs", json=body)
    assert r.status_code == 422 and r.json()["error"]["field"] == "callback.secret"
    body["callback"]["secret"] = "whsec_not-base64!"
    assert jobs_client.post("/v1/plan-jobs", json=body).json()["error"]["code"] == "bad_secret"
    with TestClient(create_app(_settings(tmp_path / "b", webhook_secret=SECRET))) as c:
        body["callback"].pop("secret")
        assert c.post("/v1/plan-jobs", json=body).status_code == 202


def test_events_stream_and_resume(jobs_client):
    job_id = jobs_client.post("/v1/plan-jobs", json=_slow(600)).json()["id"]
    text = jobs_client.get(f"/v1/plan-jobs/{job_id}/events").text
    events = [dict(line.split(": ", 1) for line in block.splitlines()) for block in text.strip().split("\n\n")]
    kinds = [(e["event"], json.loads(e["data"]).get("status")) for e in events]
    assert kinds[:3] == [("status", "queued"), ("status", "waiting"), ("status", "running")]
    assert kinds[-1] == ("status", "succeeded")
    assert any(k == "progress" for k, _ in kinds)
    ids = [int(e["id"]) for e in events]
    assert ids == sorted(ids)
    rest = jobs_client.get(f"/v1/plan-jobs/{job_id}/events", headers={"Last-Event-ID": str(ids[1])}).text
    assert rest.count("id: ") == len(ids) - 2


def test_default_store_is_a_file_in_the_data_dir(tmp_path):
    settings = Settings(data_dir=tmp_path / "d")
    assert settings.job_store_url == f"sqlite:///{tmp_path / 'd' / 'jobs.sqlite3'}"
    assert os.environ.get("NAHACO_DATA_DIR")  # the suite never writes to ~/.local
