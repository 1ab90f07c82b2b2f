"""The watchdog (issue 21): a planning thread past its deadline is counted, /readyz turns
503, and shutdown neither waits for it for good nor lets the process hang at exit."""

from __future__ import annotations

import signal
import threading
import time

import httpx
from fastapi.testclient import TestClient

from service.api.app import create_app
from service.config import Settings
from service.runtime.watchdog import Watchdog
from tests.conftest import tiny_request
from tests.servers import ServerProcess


def test_a_plan_past_its_deadline_and_margin_is_overdue():
    dog = Watchdog(margin_s=0.5)
    now = time.perf_counter()
    with dog.watch(now + 1.0, "p1"):
        assert dog.overdue(now + 1.4) == []
        (late,) = dog.overdue(now + 1.6)
        assert late.plan_id == "p1" and late.thread == threading.current_thread().name
    assert dog.overdue(now + 10) == [] and dog.running() == 0 and dog.wait_idle()


def test_waiting_for_idle_gives_up_on_an_overdue_plan():
    dog = Watchdog(margin_s=0.1)
    release = threading.Event()

    def stuck():
        with dog.watch(time.perf_counter() + 0.1):
            release.wait()

    t = threading.Thread(target=stuck)
    t.start()
    try:
        started = time.perf_counter()
        assert not dog.wait_idle()
        assert time.perf_counter() - started < 1.0
    finally:
        release.set()
        t.join()


def test_an_overdue_plan_is_counted_and_readyz_says_503(tmp_path, monkeypatch):
    settings = Settings(model_store=tmp_path / "store", warmup=False, data_dir=tmp_path / "data",
                        stall_margin_s=0.2)
    app = create_app(settings)
    release = threading.Event()
    plan = app.state.service.planner.plan
    monkeypatch.setattr(app.state.service.planner, "plan", lambda *a, **k: (release.wait(30), plan(*a, **k))[1])
    with TestClient(app) as c:
        body = tiny_request(time_limit_ms=100)
        answers = []
        poster = threading.Thread(target=lambda: answers.append(c.post("/v1/plans", json=body)))
        poster.start()
        try:
            deadline = time.time() + 10
            while (r := c.get("/readyz")).status_code == 200 and time.time() < deadline:
                time.sleep(0.05)  # overdue 0.3 s after its arrival: 0.1 s limit, 0.2 s margin
            assert r.status_code == 503 and r.json()["overdue_plans"] == 1 and "past their deadline" in r.json()["reason"]
            assert "nahaco_planning_threads_overdue 1.0" in c.get("/metrics").text
        finally:
            release.set()
            poster.join()
        assert answers[0].status_code == 200
        assert c.get("/readyz").status_code == 200
        assert "nahaco_planning_threads_overdue 0.0" in c.get("/metrics").text


def test_sigterm_exits_with_a_planning_thread_stuck(tmp_path):
    """A real process whose planner never returns (tests/stalling_service.py): /readyz
    turns 503 once the plan is overdue, and SIGTERM still ends the process (status 1, as
    a thread was left behind) soon after the margin, not never."""
    server = ServerProcess({"NAHACO_MODEL_STORE": str(tmp_path), "NAHACO_WARMUP": "false", "NAHACO_WORKERS": "1",
                            "NAHACO_MAX_TIME_LIMIT_MS": "1000", "NAHACO_STALL_MARGIN_S": "0.5"},
                           log=tmp_path / "server.log", ready_within=60, module="tests.stalling_service")
    proc, base = server.proc, server.base
    try:
        body = tiny_request(time_limit_ms=200)
        poster = threading.Thread(target=lambda: _post_ignoring_errors(f"{base}/v1/plans", body), daemon=True)
        poster.start()
        deadline = time.time() + 10
        while httpx.get(f"{base}/readyz", timeout=5).status_code == 200:
            assert time.time() < deadline, "the stuck plan was never reported"
            time.sleep(0.1)
        assert httpx.get(f"{base}/readyz", timeout=5).json()["overdue_plans"] == 1
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 1
        assert "exiting without the 1 planning threads still running" in server.output()
    finally:
        if proc.poll() is None:
            proc.kill()


def _post_ignoring_errors(url: str, body: dict) -> None:
    try:
        httpx.post(url, json=body, timeout=30)
    except httpx.HTTPError:
        pass
