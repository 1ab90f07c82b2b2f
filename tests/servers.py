"""Real service processes for the tests and benchmarks that need one (`python -m service serve`)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    """`python -m service serve` (or another ``module``'s) on a free port with ``env``
    added, ready when made."""

    def __init__(self, env: dict | None = None, log: Path | None = None, ready_within: float = 300.0,
                 module: str = "service"):
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.log_path = log
        out = open(log, "w") if log is not None else subprocess.DEVNULL
        self.proc = subprocess.Popen([sys.executable, "-m", module, "serve", "--port", str(self.port)],
                                     env={**os.environ, **(env or {})}, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.time() + ready_within
        while True:
            try:
                if httpx.get(f"{self.base}/readyz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if self.proc.poll() is not None or time.time() > deadline:
                self.proc.kill()
                raise RuntimeError(f"the service did not become ready: {self.output()}")
            time.sleep(0.2)

    def output(self) -> str:
        return self.log_path.read_text() if self.log_path is not None and self.log_path.exists() else ""

    def close(self, timeout: float = 90.0) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
        return self.proc.wait(timeout=timeout)
