"""Graceful shutdown of a real server process: SIGTERM while two plans run."""

from __future__ import annotations

import signal
import threading
import time

import httpx

from tests.conftest import tiny_request
from tests.servers import ServerProcess


def test_sigterm_finishes_running_plans_admits_none_and_exits_0(tmp_path):
    server = ServerProcess({"NAHACO_MODEL_STORE": str(tmp_path), "NAHACO_WARMUP": "false", "NAHACO_WORKERS": "2"},
                           log=tmp_path / "server.log", ready_within=60)
    proc, base = server.proc, server.base
    try:
        httpx.post(f"{base}/v1/plans", json=tiny_request(), timeout=30)  # load the kernels
        body = tiny_request()
        body["solver"] = {"time_limit_ms": 2500, "seed": 1, "stop_when_converged": False}
        results: list[httpx.Response] = []
        threads = [threading.Thread(target=lambda: results.append(httpx.post(f"{base}/v1/plans", json=body,
                                                                             timeout=30))) for _ in range(2)]
        for t in threads:
            t.start()
        time.sleep(0.7)
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.3)
        try:  # the listening socket is closed, or the service refuses: no new plan either way
            late = httpx.post(f"{base}/v1/plans", json=tiny_request(), timeout=5)
            assert late.status_code == 503 and late.json()["error"]["code"] == "shutting_down"
        except httpx.TransportError:
            pass
        for t in threads:
            t.join()
        assert [r.status_code for r in results] == [200, 200]
        assert all(r.json()["solver"]["elapsed_ms"] <= 2500 * 1.1 for r in results)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "draining" in server.output()
