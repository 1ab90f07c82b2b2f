"""Issue 21's defects on the SQLite store, each tested: callbacks that reach inside,
webhooks held up by hanging receivers or lost on restart, a cancel while the worker is
gone, a crash leaving an Idempotency-Key pending, bad Last-Event-IDs, jobs accepted that
plans refuse, and jobs without bounds. Real deliveries go to receivers on loopback only."""

from __future__ import annotations

import signal
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
import pytest
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from tests.api.test_plans import BAD
from tests.conftest import tiny_request
from tests.runtime.test_jobs import SECRET, _settings, _slow, _wait
from tests.servers import ServerProcess, free_port


class Receiver:
    """A webhook receiver on a loopback address: answers ``status`` after ``delay`` s."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, status: int = 200, delay: float = 0.0,
                 location: str | None = None):
        self.calls: list[tuple[float, dict, bytes]] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):  # noqa: N802 - http.server's name
                body = self.rfile.read(int(self.headers["content-length"]))
                outer.calls.append((time.time(), dict(self.headers), body))
                time.sleep(delay)
                self.send_response(status)
                if location:
                    self.send_header("Location", location)
                self.send_header("content-length", "0")
                self.end_headers()

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer((host, port), Handler)
        self.server.daemon_threads = True
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        self.url = f"http://{host}:{self.server.server_port}/hook"

    def close(self):
        self.server.shutdown()
        self.server.server_close()


def _with_callback(url: str, body: dict | None = None) -> dict:
    body = body or tiny_request()
    body["callback"] = {"url": url, "secret": SECRET}
    return body


# ---------------------------------------------------------------- destinations


@pytest.mark.parametrize("url", ["http://127.0.0.1:8000/x", "http://169.254.169.254/latest/meta-data",
                                 "http://[::1]/x", "http://10.0.0.7/x", "http://localhost/x"])
def test_callbacks_to_internal_addresses_are_refused_at_submission(tmp_path, url):
    with TestClient(create_app(_settings(tmp_path, webhook_allow=None))) as c:
        r = c.post("/v1/plan-jobs", json=_with_callback(url))
        assert r.status_code == 422, r.text
        assert (r.json()["error"]["code"], r.json()["error"]["field"]) == ("forbidden_destination", "callback.url")


def test_a_name_resolving_inside_is_refused_before_any_connection(tmp_path, monkeypatch):
    """A public-looking name that resolves to the metadata address: the delivery is given
    up, the job says why, and no connection is attempted (a connect stub fails if reached)."""
    reached = []
    monkeypatch.setattr(httpx.HTTPTransport, "handle_request",
                        lambda self, request: reached.append(request) or pytest.fail(f"connected to {request.url}"))
    with TestClient(create_app(_settings(tmp_path, webhook_allow=None))) as c:
        c.app.state.service.jobs.destinations.resolve = lambda host, port: ["169.254.169.254"]
        job_id = c.post("/v1/plan-jobs", json=_with_callback("https://hooks.example.com/h")).json()["id"]
        job = _wait(c, job_id, lambda j: (j["webhook"] or {}).get("given_up"))
        hook = job["webhook"]
        assert hook["given_up"] and not hook["delivered"] and hook["attempts"] == 1
        assert hook["last_error"].startswith("refused:") and "169.254.169.254" in hook["last_error"]
    assert reached == []


def test_redirects_are_not_followed(tmp_path):
    target = Receiver()
    redirecting = Receiver(status=307, location=target.url)
    try:
        with TestClient(create_app(_settings(tmp_path, webhook_max_seconds=1.0))) as c:
            job_id = c.post("/v1/plan-jobs", json=_with_callback(redirecting.url)).json()["id"]
            job = _wait(c, job_id, lambda j: (j["webhook"] or {}).get("given_up"), seconds=10)
            assert job["webhook"]["last_status"] == 307 and not job["webhook"]["delivered"]
        assert redirecting.calls and target.calls == []
    finally:
        target.close()
        redirecting.close()


# ---------------------------------------------------------------- deliveries


def test_hanging_receivers_do_not_hold_up_other_deliveries(tmp_path):
    """Two receivers that hang (3 s each answer) get two jobs each; a third host's webhook
    still goes out at once."""
    hanging = [Receiver("127.0.0.2", delay=3.0), Receiver("127.0.0.3", delay=3.0)]
    quick = Receiver()
    try:
        with TestClient(create_app(_settings(tmp_path, webhook_allow="127.0.0.0/8"))) as c:
            slow_jobs = [c.post("/v1/plan-jobs", json=_with_callback(r.url)).json()["id"]
                         for r in hanging for _ in range(2)]
            for job_id in slow_jobs:
                _wait(c, job_id, lambda j: j["status"] == "succeeded")
            time.sleep(0.3)  # the four deliveries are under way, and hang
            job_id = c.post("/v1/plan-jobs", json=_with_callback(quick.url)).json()["id"]
            job = _wait(c, job_id, lambda j: (j["webhook"] or {}).get("delivered"), seconds=10)
            ended = time.time()
            assert job["webhook"]["delivered"]
            assert quick.calls[0][0] - min(h.calls[0][0] for h in hanging) < 2.5
            assert ended - quick.calls[0][0] < 2.5
    finally:
        for r in (*hanging, quick):
            r.close()


def test_a_webhook_not_yet_delivered_at_shutdown_is_delivered_after_the_restart(tmp_path):
    """The receiver is down while the job ends and the service stops; the next start
    delivers the stored webhook, once, under the same webhook-id."""
    port = free_port()
    settings = _settings(tmp_path, webhook_max_seconds=120.0)
    with TestClient(create_app(settings)) as c:
        job_id = c.post("/v1/plan-jobs", json=_with_callback(f"http://127.0.0.1:{port}/hook")).json()["id"]
        job = _wait(c, job_id, lambda j: (j["webhook"] or {}).get("attempts", 0) >= 1)
        assert not job["webhook"]["delivered"] and job["webhook"]["last_error"] == "ConnectError"
    receiver = Receiver(port=port)
    try:
        with TestClient(create_app(settings)) as c:
            job = _wait(c, job_id, lambda j: (j["webhook"] or {}).get("delivered"), seconds=30)
            assert job["webhook"]["delivered"]
        ids = {headers["webhook-id"] for _, headers, _ in receiver.calls}
        assert ids == {f"msg_{job_id}_plan_job.succeeded"} and len(receiver.calls) == 1
    finally:
        receiver.close()


# ---------------------------------------------------------------- cancel, keys, events


def test_a_job_whose_worker_is_gone_is_cancelled_at_once(tmp_path):
    """The job is held by a worker that died (its lease, 0.2 s, is never renewed): cancel
    ends it instead of leaving it running for good."""
    with TestClient(create_app(_settings(tmp_path))) as c:
        store = c.app.state.service.jobs.store
        store.create({"id": "orphan", "status": "queued", "created": time.time(), "request": tiny_request()})
        # Held by a worker that died at once: its lease (0.2 s) is never renewed.
        lease = store.take("orphan", "a-dead-worker", 0.2)
        assert store.advance(lease, "running", 0.2)
        time.sleep(0.3)
        job = c.post("/v1/plan-jobs/orphan/cancel").json()
        assert job["status"] == "cancelled"


def test_a_crash_does_not_leave_an_idempotency_key_pending(tmp_path):
    """kill -9 while a keyed plan runs; after a restart the retry with the same key is
    planned (not 409 for a day), once the dead server's lease on the key has run out."""
    env = {"NAHACO_MODEL_STORE": str(tmp_path / "none"), "NAHACO_WARMUP": "false",
           "NAHACO_DATA_DIR": str(tmp_path / "data"), "NAHACO_JOB_STALLED_S": "1"}
    key = {"Idempotency-Key": "wave-3"}
    body = _slow(4000)
    server = ServerProcess(env, log=tmp_path / "a.log", ready_within=60)
    try:
        threading.Thread(target=lambda: _quietly(httpx.post, f"{server.base}/v1/plans", json=body, headers=key,
                                                 timeout=30), daemon=True).start()
        deadline = time.time() + 20
        while "nahaco_plans_in_flight 1.0" not in httpx.get(f"{server.base}/metrics", timeout=5).text:
            assert time.time() < deadline, "the first keyed plan never started"
            time.sleep(0.05)  # in flight: its key was claimed before it was admitted
        again = httpx.post(f"{server.base}/v1/plans", json=body, headers=key, timeout=30)
        assert again.status_code == 409  # still being served
        server.proc.send_signal(signal.SIGKILL)
        server.proc.wait(timeout=10)
    finally:
        if server.proc.poll() is None:
            server.proc.kill()
    time.sleep(1.2)
    server = ServerProcess(env, log=tmp_path / "b.log", ready_within=60)
    try:
        body["solver"]["time_limit_ms"] = 300
        r = httpx.post(f"{server.base}/v1/plans", json=body, headers=key, timeout=30)
        assert r.status_code == 422 and r.json()["error"]["code"] == "idempotency_key_reused"  # body differs
        body["solver"]["time_limit_ms"] = 4000
        r = httpx.post(f"{server.base}/v1/plans", json=body, headers=key, timeout=30)
        assert r.status_code == 200, r.text
    finally:
        server.close()


def _quietly(f, *args, **kwargs):
    try:
        f(*args, **kwargs)
    except httpx.HTTPError:
        pass


@pytest.mark.parametrize("value", ["abc", "\u00b2", "12a", "-1", "1" * 19, "9" * 400, "0x10", " 5"])
def test_a_bad_last_event_id_is_a_422(tmp_path, value):
    with TestClient(create_app(_settings(tmp_path))) as c:
        job_id = c.post("/v1/plan-jobs", json=tiny_request()).json()["id"]
        r = c.get(f"/v1/plan-jobs/{job_id}/events", headers={"Last-Event-ID": value.encode("utf-8")})
        assert r.status_code == 422 and r.json()["error"]["field"] == "Last-Event-ID"
        empty = c.get(f"/v1/plan-jobs/{job_id}/events", headers={"Last-Event-ID": ""})
        assert empty.status_code == 200 and "event: status" in empty.text


# ---------------------------------------------------------------- checks and bounds


@pytest.fixture(scope="module")
def checked_client(tmp_path_factory):
    with TestClient(create_app(_settings(tmp_path_factory.mktemp("checked")))) as c:
        yield c


_AS_PLANS = [b for b in BAD if b[2] != 503]  # 503: no model, which the fixture's store lacks either way


@pytest.mark.parametrize(("name", "mutate", "status", "code", "field"), _AS_PLANS, ids=[b[0] for b in _AS_PLANS])
def test_plan_jobs_refuse_what_plans_refuse(checked_client, name, mutate, status, code, field):
    """Each bad input of tests/api/test_plans.py: POST /v1/plan-jobs refuses it as POST
    /v1/plans does (status, code, field) and stores nothing."""
    body = tiny_request()
    mutate(body)
    r = checked_client.post("/v1/plan-jobs", json=body)
    assert r.status_code == status, r.text
    assert (r.json()["error"]["code"], r.json()["error"]["field"]) == (code, field)
    assert checked_client.app.state.service.jobs.store.count() == 0


def test_jobs_beyond_the_bound_are_refused_with_retry_after(tmp_path):
    with TestClient(create_app(_settings(tmp_path, max_jobs=2, workers=1))) as c:
        ids = [c.post("/v1/plan-jobs", json=_slow(1500)).json()["id"] for _ in range(2)]
        r = c.post("/v1/plan-jobs", json=_slow(1500))
        assert r.status_code == 503 and r.json()["error"]["code"] == "too_many_jobs" and int(r.headers["Retry-After"]) >= 1
        for job_id in ids:
            c.post(f"/v1/plan-jobs/{job_id}/cancel")
        assert c.post("/v1/plan-jobs", json=tiny_request()).status_code == 202


def test_a_job_request_over_the_stored_size_is_413(tmp_path):
    with TestClient(create_app(_settings(tmp_path, max_job_bytes=500))) as c:
        r = c.post("/v1/plan-jobs", json=tiny_request())
        assert r.status_code == 413 and r.json()["error"]["field"] == "request"


def test_finished_jobs_are_deleted_after_the_retention(tmp_path):
    with TestClient(create_app(_settings(tmp_path, job_retention_s=0.2))) as c:
        old = c.post("/v1/plan-jobs", json=tiny_request()).json()["id"]
        _wait(c, old, lambda j: j["status"] == "succeeded")
        time.sleep(0.3)
        c.app.state.service.jobs._purged = 0.0  # purges run at most once a minute
        c.post("/v1/plan-jobs", json=tiny_request())
        assert c.get(f"/v1/plan-jobs/{old}").status_code == 404


def test_two_services_cannot_share_one_sqlite_store(tmp_path):
    settings = _settings(tmp_path)
    with TestClient(create_app(settings)):
        with pytest.raises(RuntimeError, match="another process holds the job store"):
            with TestClient(create_app(Settings(**{**settings.model_dump(), "warmup": False}))):
                pass


def test_callback_secrets_are_sealed_in_the_store(tmp_path):
    """The job store never holds a callback's secret in the clear; the webhook is still
    signed with it."""
    receiver = Receiver()
    settings = _settings(tmp_path)
    try:
        with TestClient(create_app(settings)) as c:
            job_id = c.post("/v1/plan-jobs", json=_with_callback(receiver.url)).json()["id"]
            _wait(c, job_id, lambda j: (j["webhook"] or {}).get("delivered"))
        raw = b"".join(p.read_bytes() for p in settings.data_dir.glob("jobs.sqlite3*") if p.suffix != ".key")
        assert SECRET.encode() not in raw and SECRET.removeprefix("whsec_").encode() not in raw
        _, headers, payload = receiver.calls[0]
        from standardwebhooks import Webhook

        lower = {k.lower(): v for k, v in headers.items()}
        Webhook(SECRET).verify(payload, {k: lower[k] for k in ("webhook-id", "webhook-timestamp", "webhook-signature")})
    finally:
        receiver.close()


def test_replicas_on_postgresql_need_a_shared_key_for_callback_secrets(tmp_path):
    from service.runtime.jobs import Jobs

    shared = Settings(job_store="postgresql://db/nahaco", data_dir=tmp_path)
    assert Jobs._secret_box(shared) is None  # no key: callbacks' own secrets are refused (422)
    keyed = Settings(job_store="postgresql://db/nahaco", data_dir=tmp_path,
                     secrets_key="kq0F3oK0lKbR7r3Xo2x5mN6b8cD9eF1gH2iJ3kL4mN0=")
    box = Jobs._secret_box(keyed)
    assert box.open(box.seal(SECRET)) == SECRET and box.seal(SECRET) != box.seal(SECRET)


def test_the_secrets_key_rotates():
    """New key first: new secrets are sealed with it, and the old key still opens old ones."""
    from cryptography.fernet import Fernet

    from service.runtime.secrets import SecretBox

    old, new = Fernet.generate_key().decode(), Fernet.generate_key().decode()
    sealed_before = SecretBox(old).seal(SECRET)
    rotated = SecretBox(f"{new}, {old}")
    assert rotated.open(sealed_before) == SECRET
    assert SecretBox(new).open(rotated.seal(SECRET)) == SECRET and SecretBox(new).open(sealed_before) is None
