"""Plan jobs: submitted, run on the planning pool like any plan, watched, cancelled, notified.

A job is checked as ``POST /v1/plans`` checks a plan, then stored ``queued``; a queue
(:mod:`service.runtime.queues`) hands it to a worker, which takes it under a lease
(``waiting``: it waits for a free planning place under the same admission as synchronous
plans), plans it (``running``), and ends it. Every write of the worker is fenced by its
lease (:mod:`service.runtime.jobstore`), which its heartbeat renews; every
``job_progress_s`` the job's best plan so far, its progress and an event are stored, and
a cancel request (set by any replica) is picked up. A job whose worker died is taken up
by another replica once its lease runs out (PostgreSQL), or by the next start (SQLite);
cancelled then, it ends at once. Its end carries its webhook (the outbox, delivered by
:mod:`service.runtime.webhooks`).

A job's time limit counts from the moment it starts planning, not from its submission.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from service.config import Settings
from service.domain.errors import InvalidRequest, NotFound, Overloaded, ServiceError, TooLarge
from service.domain.schemas import (
    Baseline,
    BaselineRoute,
    KeptPlan,
    PlanJob,
    PlanJobRequest,
    PlanRequest,
    PlanResponse,
)
from service.planning.estimate import estimate
from service.planning.planner import Planner, Progress, check_estimate, time_limit_ms
from service.runtime.admission import Admission
from service.runtime.destinations import Destinations, RefusedDestination
from service.runtime.jobstore import FINISHED, JobStore, Lease, Notice
from service.runtime.metrics import Metrics
from service.runtime.queues import open_queue
from service.runtime.secrets import SecretBox, key_file
from service.runtime.watchdog import Watchdog
from service.runtime.webhooks import Deliverer, valid_secret

log = logging.getLogger("service.jobs")


@dataclass(frozen=True)
class Executor:
    """What jobs plan on, given by the service: its planner, pool, admission, metrics."""

    settings: Settings
    planner: Planner
    pool: ThreadPoolExecutor
    admission: Admission
    metrics: Metrics
    watchdog: Watchdog


def _iso(t: float | None) -> str | None:
    return None if t is None else datetime.fromtimestamp(t, timezone.utc).isoformat()


def view(job: dict) -> PlanJob:
    """The job as the API shows it."""
    return PlanJob.model_validate({
        "id": job["id"], "status": job["status"], "created": _iso(job["created"]), "started": _iso(job["started"]),
        "finished": _iso(job["finished"]), "progress": job["progress"], "result": job["result"],
        "error": job["error"], "webhook": job["webhook"],
    })


class _Lost(Exception):
    """This worker's lease on the job ran out and another holds it: write nothing more."""


class Jobs:
    """Plan jobs of one replica over the shared store."""

    def __init__(self, executor: Executor, store: JobStore):
        self.x = executor
        self.settings = s = executor.settings
        self.store = store
        self.worker = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.destinations = Destinations(s.webhook_allow)
        self.box = self._secret_box(s)
        self.deliverer = Deliverer(store, self.destinations, self._secret, self.worker, s.webhook_max_seconds,
                                   workers=s.webhook_workers, per_host=s.webhook_per_host)
        self._cancels: dict[str, threading.Event] = {}  # jobs held by this process
        self._lock = threading.Lock()
        self._keeper = ThreadPoolExecutor(1, thread_name_prefix="keep-plans")
        self._unwritten: dict[str, tuple[str | None, dict]] = {}  # kept plans not yet in the store
        self.queue = open_queue(s, store, self.worker, self.run, self._place_free)
        self._purged = 0.0

    @staticmethod
    def _secret_box(s: Settings) -> SecretBox | None:
        if s.secrets_key:
            return SecretBox(s.secrets_key)
        if s.job_store_url.startswith("sqlite:///"):
            return SecretBox(key_file(Path(s.job_store_url.removeprefix("sqlite:///") + ".key")))
        return None  # replicas would not share a key: callbacks' own secrets are refused

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> None:
        if self.settings.job_store_url.startswith("sqlite:"):
            self._recover()
        self.deliverer.start()
        self.queue.start()

    def _recover(self) -> None:
        """A SQLite store has one replica, which holds its lock: every job held when it
        starts was its predecessor's, which stopped. Back to the queue, or failed as
        interrupted after ``job_attempts`` starts."""
        again = failed = 0
        for job_id, worker, attempts in self.store.held():
            lease = Lease(job_id, worker, attempts)
            if attempts >= self.settings.job_attempts:
                failed += self._end(lease, "failed", error=self._interrupted(attempts, "the service stopped"))
            else:
                again += self.store.advance(lease, "queued")
        if again or failed:
            log.warning("after a restart: %d interrupted jobs queued again, %d failed as interrupted", again, failed)

    def stop(self, grace: float) -> None:
        """Stop taking jobs; wait up to ``grace`` s for those planning here."""
        self.queue.stop(grace)
        self.deliverer.close()
        self._keeper.shutdown(wait=True)  # the plans answered are kept before the store closes
        self.store.close()

    # ---------------------------------------------------------------- API

    def check(self, request: PlanJobRequest) -> None:
        """Everything ``POST /v1/plans`` would refuse, refused now (not when it runs)."""
        s = self.settings
        if len(request.model_dump_json(exclude={"callback"})) > s.max_job_bytes:
            raise TooLarge("too_large", f"a job's request is stored; at most {s.max_job_bytes} bytes",
                           "request")
        check_estimate(s, request)
        self.x.planner.check(request)
        if request.callback is not None:
            secret = request.callback.secret or s.webhook_secret
            if secret is None:
                raise InvalidRequest("missing_secret", "a callback needs a secret, or the service's "
                                     "NAHACO_WEBHOOK_SECRET", "callback.secret")
            if not valid_secret(secret):
                raise InvalidRequest("bad_secret", "a Standard Webhooks secret is whsec_ and the base64 of 16 "
                                     "to 64 bytes", "callback.secret")
            if request.callback.secret is not None and self.box is None:
                raise InvalidRequest("secrets_unsealed", "this service stores no callback secrets: it has no "
                                     "NAHACO_SECRETS_KEY to seal them with; use NAHACO_WEBHOOK_SECRET",
                                     "callback.secret")
            try:
                self.destinations.check_form(request.callback.url)
            except RefusedDestination as exc:
                raise InvalidRequest("forbidden_destination", str(exc), "callback.url") from None

    # ---------------------------------------------------------------- kept plans

    def keep(self, response: PlanResponse, tenant: str | None) -> None:
        """Keep a plan's routes and totals for NAHACO_PLAN_RETENTION_S (baselines by id).

        Off the request's path: the plan is kept in memory at once (so a baseline naming it
        right after the answer finds it here) and written by the keeper thread; the write
        took 2-3 ms of a 25 ms plan's answer when awaited."""
        plan = {"plan_id": response.plan_id, "routes": [{"agv": r.agv, "stops": r.stops} for r in response.routes],
                "totals": response.totals.model_dump(mode="json")}
        with self._lock:
            self._unwritten[response.plan_id] = (tenant, plan)
        self._keeper.submit(self._write_kept, response.plan_id, tenant, plan)

    def _write_kept(self, plan_id: str, tenant: str | None, plan: dict) -> None:
        try:
            self.store.keep_plan(plan_id, tenant, plan)
        except Exception:
            log.exception("keeping plan %s failed", plan_id)
        finally:
            with self._lock:
                self._unwritten.pop(plan_id, None)

    def kept(self, plan_id: str, tenant: str | None) -> KeptPlan:
        with self._lock:
            found = self._unwritten.get(plan_id)
        if found is None:
            found = self.store.kept_plan(plan_id)
        if found is None or found[0] != tenant:
            raise NotFound("not_found", f"no kept plan {plan_id!r} (plans are kept "
                           f"{self.settings.plan_retention_s:.0f} s)")
        plan = found[1]
        return KeptPlan(plan_id=plan_id, routes=[{"agv": r["agv"], "stops": r["stops"]} for r in plan["routes"]],
                        totals=plan["totals"])

    def resolve_baseline(self, request: PlanRequest, tenant: str | None) -> PlanRequest:
        """The request with a baseline given by plan_id replaced by that plan's routes."""
        b = request.baseline
        if b is None or b.plan_id is None:
            return request
        try:
            kept = self.kept(b.plan_id, tenant)
        except NotFound as exc:
            raise InvalidRequest("unknown_plan", exc.message, "baseline.plan_id") from None
        routes = [BaselineRoute(agv=r.agv, stops=r.stops) for r in kept.routes]
        return request.model_copy(update={"baseline": Baseline(routes=routes)})

    def submit(self, request: PlanJobRequest, job_id: str | None = None, tenant: str | None = None) -> dict:
        """Check, store and queue a new job (of ``tenant``); refuses (ServiceError) before storing."""
        s = self.settings
        request = self.resolve_baseline(request, tenant)
        self._purge()
        active = self.store.count_active()
        if active >= s.max_jobs:
            raise Overloaded("too_many_jobs", f"{active} plan jobs are queued or running, the most this service "
                             "keeps", retry_after=max(1, int(s.default_time_limit_ms / 1000)))
        self.check(request)
        callback = None
        if request.callback is not None:
            own = request.callback.secret
            callback = {"url": request.callback.url, "secret": None if own is None else self.box.seal(own)}
        raw = request.model_dump(mode="json", exclude={"callback"}, exclude_unset=True)  # as sent: defaults stay unset
        job = {
            "id": job_id or uuid.uuid4().hex, "status": "queued", "created": time.time(), "request": raw,
            "callback": callback, "size": len(json.dumps(raw)), "tenant": tenant,
        }
        self.store.create(job)
        self.queue.enqueue(job["id"])
        return self.store.get(job["id"])

    def get(self, job_id: str, tenant: str | None = None) -> dict:
        """The job; another tenant's is not found (as if it did not exist)."""
        job = self.store.get(job_id)
        if job is None or job["tenant"] != tenant:
            raise NotFound("not_found", f"no plan job {job_id!r}")
        return job

    def cancel(self, job_id: str, tenant: str | None = None, wait: float = 1.5) -> dict:
        """Stop a job: a queued one never starts; a running one stops searching and keeps
        its best plan; one whose worker died ends at once. Waits up to ``wait`` s for it to
        end; idempotent."""
        job = self.get(job_id, tenant)
        if job["status"] in FINISHED:
            return job
        self.store.update(job_id, cancel_requested=True)
        with self._lock:
            event = self._cancels.get(job_id)
        if event is not None:
            event.set()
        deadline = time.monotonic() + wait
        while True:
            # Queued, or held by a worker whose lease ran out: nobody else will end it.
            if self._end_unheld(job_id):
                break
            job = self.store.get(job_id, ("status",))
            if job is None or job["status"] in FINISHED or time.monotonic() >= deadline:
                break
            time.sleep(0.05)
        return self.get(job_id, tenant)

    def _end_unheld(self, job_id: str) -> bool:
        notice = self._notice
        if self.store.end(job_id, "cancelled", {}, notice=notice):
            self._ended("cancelled")
            return True
        if self.store.end(job_id, "cancelled", {}, expired_only=True, notice=notice):
            log.warning("plan job %s cancelled while its worker was gone", job_id)
            self._ended("cancelled")
            return True
        return False

    # ---------------------------------------------------------------- running

    def run(self, job_id: str, lease: Lease | None = None) -> None:
        """Plan one job to its end (blocking; on a queue's thread). Without a ``lease``
        (procrastinate), take the job first: a job another worker holds under a live
        lease is waited for, so that it is planned again if that worker has died."""
        while lease is None:
            lease = self.store.take(job_id, self.worker, self.settings.job_stalled_s)
            if lease is not None:
                break
            job = self.store.get(job_id, ("status", "cancel_requested"))
            if job is None or job["status"] in FINISHED:
                return
            if job["status"] == "queued" and job["cancel_requested"]:
                self._end_unheld(job_id)
                return
            time.sleep(0.5)
        try:
            self._run_held(lease)
        except _Lost:
            log.warning("plan job %s: this worker's lease ran out and another took the job; its results here "
                        "are dropped", job_id)

    def _run_held(self, lease: Lease) -> None:
        job = self.store.get(lease.job_id)
        assert job is not None
        if job["cancel_requested"]:
            self._end(lease, "cancelled")
            return
        if lease.attempt > self.settings.job_attempts:
            # Taken over from workers that died with it, too often: say so, do not loop.
            self._end(lease, "failed", error=self._interrupted(lease.attempt - 1, "its worker died"))
            return
        request = PlanRequest.model_validate(job["request"])
        cancel, lost = threading.Event(), threading.Event()
        with self._lock:
            self._cancels[lease.job_id] = cancel
        beat = threading.Thread(target=self._heartbeat, args=(lease, cancel, lost), daemon=True,
                                name=f"lease-{lease.job_id[:8]}")
        beat.start()
        ticket = None
        try:
            ticket = self._planning_place(request, cancel)
            if ticket is None:  # cancelled, or shutting down, before a place was free
                if cancel.is_set() and not lost.is_set():
                    self._end(lease, "cancelled")
                elif not lost.is_set():  # back to the queue, for this replica's successor or another
                    self.store.advance(lease, "queued")
                return
            if not self.store.advance(lease, "running", self.settings.job_stalled_s, started=time.time()):
                raise _Lost
            try:
                response = self.x.pool.submit(self._plan, request, lease, ticket, cancel, lost).result()
            except ServiceError as exc:
                self._end(lease, "failed", error=exc.body()["error"])
                return
            except _Lost:
                raise
            except Exception:
                log.exception("plan job %s failed", lease.job_id)
                self._end(lease, "failed", error={
                    "code": "internal_error", "message": "the service failed to plan this job", "field": None})
                return
            if lost.is_set():
                raise _Lost
            self._end(lease, "cancelled" if cancel.is_set() else "succeeded",
                      result=response.model_dump(mode="json"),
                      progress={"elapsed_ms": response.solver.elapsed_ms, "iterations": response.solver.iterations,
                                "best_cost": response.totals.cost})
        finally:
            if ticket is not None:
                self.x.admission.release(ticket)
            with self._lock:
                self._cancels.pop(lease.job_id, None)
            lost.set()  # ends the heartbeat
            beat.join(timeout=5)

    def _end(self, lease: Lease, status: str, **fields) -> bool:
        if not self.store.end(lease.job_id, status, fields, lease=lease, notice=self._notice):
            raise _Lost
        self._ended(status)
        return True

    def _ended(self, status: str) -> None:
        self.x.metrics.jobs.labels(status).inc()
        self.deliverer.wake()

    @staticmethod
    def _interrupted(attempts: int, what: str) -> dict:
        return {"code": "interrupted", "message": f"{what} while planning, {attempts} times", "field": None}

    def _place_free(self) -> bool:
        a = self.x.admission
        return a.is_open and a.in_flight < a.workers

    def _planning_place(self, request: PlanRequest, cancel: threading.Event):
        """Wait for a free planning place (never queue behind plans: a job waits here)."""
        admission = self.x.admission
        memory = estimate(request).memory_mb
        while not cancel.is_set():
            if admission.in_flight < admission.workers:
                now = time.perf_counter()
                limit = (time_limit_ms(self.settings, request) or self.settings.max_time_limit_ms) / 1000.0
                try:
                    ticket = admission.admit(now, now + limit, memory)
                except ServiceError:
                    if not admission.is_open:
                        return None
                else:
                    if not ticket.queued:
                        return ticket
                    admission.release(ticket)
            time.sleep(0.05)
        return None

    def _plan(self, request: PlanRequest, lease: Lease, ticket, cancel: threading.Event, lost: threading.Event):
        self.x.admission.start(ticket)
        last = [0.0]

        def published(progress: Progress) -> None:
            now = time.monotonic()
            if now - last[0] < self.settings.job_progress_s or lost.is_set():
                return
            last[0] = now
            figures = {"elapsed_ms": round(progress.elapsed_ms, 3), "iterations": progress.iterations,
                       "best_cost": progress.best_cost}
            if not self.store.heartbeat(lease, self.settings.job_stalled_s,
                                        event=("progress", {**figures, "attempt": lease.attempt}),
                                        progress=figures, result=progress.best().model_dump(mode="json")):
                lost.set()
                cancel.set()

        start = time.perf_counter()
        deadline = start + (time_limit_ms(self.settings, request) or self.settings.max_time_limit_ms) / 1000.0
        with self.x.watchdog.watch(deadline, lease.job_id):
            return self.x.planner.plan(request, start=start, plan_id=lease.job_id, cancel=cancel,
                                       on_progress=published)

    def _heartbeat(self, lease: Lease, cancel: threading.Event, lost: threading.Event) -> None:
        """Renew the lease every heartbeat interval, and pick up a cancel request set by
        any replica (the store is the only channel). A renewal refused means another
        worker has the job: stop searching, write nothing."""
        s = self.settings
        renewed = time.monotonic()
        while not lost.wait(0.25):
            try:
                if time.monotonic() - renewed >= s.job_heartbeat_s:
                    if not self.store.heartbeat(lease, s.job_stalled_s):
                        lost.set()
                        cancel.set()
                        return
                    renewed = time.monotonic()
                job = self.store.get(lease.job_id, ("cancel_requested",))
                if job is None or job["cancel_requested"]:
                    cancel.set()
            except Exception:  # the store may be briefly away: the lease still has time
                log.exception("plan job %s: renewing its lease failed", lease.job_id)

    # ---------------------------------------------------------------- notices, retention

    def _secret(self, job: dict) -> str | None:
        """The secret to sign the job's webhook with: its own (unsealed), or the service's."""
        sealed = (job.get("callback") or {}).get("secret")
        if sealed is None:
            return self.settings.webhook_secret
        return self.box.open(sealed) if self.box is not None else None

    @staticmethod
    def _notice(job: dict) -> Notice | None:
        if job["callback"] is None:
            return None
        kind = f"plan_job.{job['status']}"
        payload = json.dumps({"type": kind, "timestamp": datetime.now(timezone.utc).isoformat(),
                              "data": view(job).model_dump(mode="json")})
        return Notice(job["callback"]["url"], kind, payload)

    def _purge(self) -> None:
        """Delete jobs that ended more than ``job_retention_s`` ago (at most once a minute)."""
        now = time.time()
        if now - self._purged < 60:
            return
        self._purged = now
        removed = self.store.purge(now - self.settings.job_retention_s)
        self.store.purge_plans(now - self.settings.plan_retention_s)
        if removed:
            log.info("deleted %d plan jobs that ended over %.0f s ago", removed, self.settings.job_retention_s)
