"""Webhooks from the job store's outbox, signed per Standard Webhooks, retried with back-off.

A job's end writes its webhook into the outbox in the same transaction (see
:meth:`JobStore.end`); every replica's :class:`Deliverer` sends what is due. Each row is
leased while one replica sends it, so it goes out at least once however replicas die,
always under the same ``webhook-id``; a receiver drops repeats by it. The body is the job
as ``GET /v1/plan-jobs/{id}`` returned it when it ended, wrapped as Standard Webhooks
suggests (``type``, ``timestamp``, ``data``); the headers ``webhook-id``,
``webhook-timestamp`` and ``webhook-signature`` are made by the ``standardwebhooks``
package.

Deliveries run on a bounded pool of their own, at most ``per_host`` at once to one host,
so a receiver that hangs holds two threads, not every delivery. Destinations are checked
and pinned by :mod:`service.runtime.destinations`. Failed attempts (an error or a
non-2xx answer) are retried with exponential back-off and full jitter until
``max_seconds`` after the job ended. The job records each attempt's outcome: delivered or
not, the status code, the kind of error; never what another host answered.
"""

from __future__ import annotations

import base64
import binascii
import logging
import random
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone
from urllib.parse import urlsplit

import httpx
from standardwebhooks import Webhook

from service.runtime.destinations import Destinations, RefusedDestination
from service.runtime.jobstore import JobStore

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


def backoff(attempts: int, first_delay: float) -> float:
    """Full jitter (AWS's "exponential back-off and jitter"): uniform in [0, first * 2^(k-1)]."""
    return random.uniform(0, first_delay * 2 ** min(attempts - 1, 20))


class Deliverer:
    """Sends the outbox's due webhooks from one replica."""

    def __init__(self, store: JobStore, destinations: Destinations, secret_of: Callable[[dict], str | None],
                 owner: str, max_seconds: float = 60.0, workers: int = 8, per_host: int = 2,
                 timeout: float = 5.0, first_delay: float = 0.5, poll_s: float = 0.25):
        self.store = store
        self.destinations = destinations
        self.secret_of = secret_of
        self.owner = owner
        self.max_seconds = max_seconds
        self.workers = workers
        self.per_host = per_host
        self.timeout = timeout
        self.first_delay = first_delay
        self.poll_s = poll_s
        self.lease_s = timeout + 10.0  # one attempt, with room: a replica that dies mid-attempt frees it
        self.pool = ThreadPoolExecutor(workers, thread_name_prefix="webhook")
        # No proxy from the environment (it would see every callback), no redirects
        # (a public host could send the POST on to an internal one).
        self.client = httpx.Client(timeout=timeout, follow_redirects=False, trust_env=False)
        self._busy: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="webhook-outbox", daemon=True)
        self._thread.start()

    def wake(self) -> None:
        self._wake.set()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._dispatch()
            except Exception:  # the store may be briefly away; the next round tries again
                log.exception("reading the webhook outbox failed")
            self._wake.wait(self.poll_s)
            self._wake.clear()

    def _dispatch(self) -> None:
        with self._lock:
            free = self.workers - sum(self._busy.values())
        if free <= 0:
            return
        for row in self.store.due_deliveries(4 * self.workers):
            host = (urlsplit(row["url"]).hostname or "").lower()
            with self._lock:
                if free <= 0 or self._busy[host] >= self.per_host:
                    continue
            if not self.store.lease_delivery(row["id"], self.owner, self.lease_s):
                continue  # another replica took it
            with self._lock:
                self._busy[host] += 1
            free -= 1
            self.pool.submit(self._attempt, row, host)

    def _attempt(self, row: dict, host: str) -> None:
        try:
            self._send(row)
        except Exception:
            log.exception("webhook %s failed", row["msg_id"])
        finally:
            with self._lock:
                self._busy[host] -= 1
                if self._busy[host] <= 0:
                    del self._busy[host]
            self._wake.set()

    def _send(self, row: dict) -> None:
        job = self.store.get(row["job_id"], ("callback",))
        attempts = row["attempts"] + 1
        status, error, final = None, None, False
        secret = self.secret_of(job) if job is not None else None
        if secret is None:
            error, final = "no secret to sign with", True
        else:
            try:
                pinned = self.destinations.pin(row["url"])
            except RefusedDestination as exc:
                error, final = f"refused: {exc}", True
            else:
                now = datetime.now(timezone.utc)
                headers = {"content-type": "application/json", "host": pinned.host_header,
                           "webhook-id": row["msg_id"], "webhook-timestamp": str(int(now.timestamp())),
                           "webhook-signature": Webhook(secret).sign(row["msg_id"], now, row["payload"])}
                try:
                    r = self.client.post(pinned.url, content=row["payload"], headers=headers,
                                         extensions={"sni_hostname": pinned.server_name})
                    status = r.status_code
                except httpx.HTTPError as exc:
                    error = type(exc).__name__  # the kind only: the message may quote the host
        delivered = status is not None and 200 <= status < 300
        next_at = time.time() + backoff(attempts, self.first_delay)
        state = "delivered" if delivered else "pending"
        if not delivered and (final or next_at > row["created"] + self.max_seconds):
            state = "failed"
        if not self.store.record_delivery(row["id"], self.owner, attempts, state, next_at):
            return  # our lease ran out and another replica has it now
        if job is not None:
            self.store.update(row["job_id"], webhook={
                "url": row["url"], "id": row["msg_id"], "attempts": attempts, "delivered": delivered,
                "given_up": state == "failed", "last_status": status, "last_error": error})
        if state == "failed":
            log.warning("webhook %s to %s given up after %d attempts (%s)", row["msg_id"], host_of(row["url"]),
                        attempts, error or status)

    def close(self) -> None:
        """Stop sending; attempts under way finish or, if this process ends first, their
        lease runs out and a replica (or this one's successor) sends them again."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.pool.shutdown(wait=False, cancel_futures=True)


def host_of(url: str) -> str:
    return urlsplit(url).hostname or "?"
