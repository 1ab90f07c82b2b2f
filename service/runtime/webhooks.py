"""Webhooks on job completion, signed per Standard Webhooks, retried with back-off.

The body is the job as ``GET /v1/plan-jobs/{id}`` returns it, wrapped as Standard
Webhooks suggests (``type``, ``timestamp``, ``data``); the headers ``webhook-id``,
``webhook-timestamp`` and ``webhook-signature`` are made by the ``standardwebhooks``
package, so a receiver verifies them with the same package or any other implementation.
Failed deliveries (an error or a non-2xx answer) are retried with exponential back-off
and full jitter until ``max_seconds`` have passed; every attempt is recorded on the job.
"""

from __future__ import annotations

import base64
import binascii
import json
import logging
import random
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone

import httpx
from standardwebhooks import Webhook

log = logging.getLogger("service.webhooks")


def valid_secret(secret: str) -> bool:
    """A Standard Webhooks secret: ``whsec_`` and the base64 of 16 to 64 bytes."""
    if not secret.startswith("whsec_"):
        return False
    try:
        key = base64.b64decode(secret.removeprefix("whsec_"), validate=True)
    except binascii.Error:
        return False
    return 16 <= len(key) <= 64


class Deliverer:
    """Delivers webhooks on a small pool of its own, so planning never waits for a receiver."""

    def __init__(self, max_seconds: float = 60.0, first_delay: float = 0.5, timeout: float = 5.0):
        self.max_seconds = max_seconds
        self.first_delay = first_delay
        self.timeout = timeout
        self.pool = ThreadPoolExecutor(2, thread_name_prefix="webhook")
        self._stopping = threading.Event()

    def send(self, url: str, secret: str, event_type: str, job: dict, record: Callable[[dict], None]) -> None:
        """Queue a delivery; ``record`` receives the delivery state after each attempt."""
        self.pool.submit(self._deliver, url, secret, event_type, job, record)

    def _deliver(self, url: str, secret: str, event_type: str, job: dict, record: Callable[[dict], None]) -> None:
        msg_id = f"msg_{job['id']}_{event_type}"
        payload = json.dumps({"type": event_type, "timestamp": datetime.now(timezone.utc).isoformat(), "data": job})
        hook = Webhook(secret)
        start = time.monotonic()
        state = {"url": url, "attempts": 0, "delivered": False, "last_status": None, "last_error": None}
        delay = self.first_delay
        while True:
            now = datetime.now(timezone.utc)
            headers = {"content-type": "application/json", "webhook-id": msg_id,
                       "webhook-timestamp": str(int(now.timestamp())),
                       "webhook-signature": hook.sign(msg_id, now, payload)}
            state["attempts"] += 1
            try:
                r = httpx.post(url, content=payload, headers=headers, timeout=self.timeout)
                state["last_status"], state["last_error"] = r.status_code, None
                state["delivered"] = 200 <= r.status_code < 300
            except httpx.HTTPError as exc:
                state["last_status"], state["last_error"] = None, f"{type(exc).__name__}: {exc}"
            record(dict(state))
            if state["delivered"]:
                return
            # Full jitter (AWS's "exponential back-off and jitter"): uniform in [0, delay].
            wait = random.uniform(0, delay)
            if time.monotonic() - start + wait > self.max_seconds or self._stopping.wait(wait):
                log.warning("webhook for job %s to %s given up after %d attempts", job["id"], url, state["attempts"])
                return
            delay *= 2

    def close(self, wait: bool = False) -> None:
        self._stopping.set()
        self.pool.shutdown(wait=wait, cancel_futures=not wait)
