"""Graceful shutdown of a real server process: SIGTERM while two plans run."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import httpx

from tests.conftest import tiny_request


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_sigterm_finishes_running_plans_admits_none_and_exits_0(tmp_path):
    port = _free_port()
    env = {**os.environ, "NAHACO_MODEL_STORE": str(tmp_path), "NAHACO_WARMUP": "false", "NAHACO_WORKERS": "2"}
    proc = subprocess.Popen([sys.executable, "-m", "service", "serve", "--port", str(port)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 60
        while True:
            try:
                if httpx.get(f"{base}/readyz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.time() < deadline and proc.poll() is None, "the server did not become ready"
            time.sleep(0.2)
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
        out = proc.stdout.read().decode() if proc.stdout else ""
    assert "draining" in out
