"""Plan jobs: submitted, run on the planning pool like any plan, watched, cancelled, notified.

A job is minted (its id) when it is accepted and lives in the job store. A queue hands
jobs to workers: with SQLite a local queue in this process; with PostgreSQL a
procrastinate queue shared by every replica (:mod:`service.runtime.pgqueue`). A worker
waits for a free planning place under the same admission as synchronous plans, then
plans; every ``job_progress_s`` the job's best plan so far, its progress and an event
are stored, and a cancel request (set by any replica) is picked up. When the job ends its
callback, if any, receives it as a signed webhook.

A job's time limit counts from the moment it starts planning, not from its submission.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from datetime import datetime, timezone
from typing import TYPE_CHECKING

from service.domain.errors import InvalidRequest, NotFound, ServiceError
from service.domain.schemas import PlanJob, PlanJobRequest, PlanRequest
from service.planning.estimate import estimate
from service.planning.planner import Progress, check_estimate, check_limits, time_limit_ms
from service.runtime.jobstore import FINISHED, JobStore
from service.runtime.webhooks import Deliverer, valid_secret

if TYPE_CHECKING:
    from service.runtime.service import Service

log = logging.getLogger("service.jobs")


def _iso(t: float | None) -> str | None:
    return None if t is None else datetime.fromtimestamp(t, timezone.utc).isoformat()


def view(job: dict) -> PlanJob:
    """The job as the API shows it."""
    return PlanJob.model_validate({
        "id": job["id"], "status": job["status"], "created": _iso(job["created"]), "started": _iso(job["started"]),
        "finished": _iso(job["finished"]), "progress": job["progress"], "result": job["result"],
        "error": job["error"], "webhook": job["webhook"],
    })


class Jobs:
    """Plan jobs of one replica over the shared store."""

    def __init__(self, service: Service, store: JobStore):
        self.service = service
        self.store = store
        self.settings = service.settings
        self.worker = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.deliverer = Deliverer(self.settings.webhook_max_seconds)
        self._cancels: dict[str, threading.Event] = {}  # jobs planning in this process
        self._lock = threading.Lock()
        if self.settings.job_store_url.startswith("sqlite:"):
            self.queue = LocalQueue(self)
        else:
            from service.runtime.pgqueue import ProcrastinateQueue

            self.queue = ProcrastinateQueue(self, self.settings.job_store_url)

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> None:
        self.queue.start()

    def stop(self, grace: float) -> None:
        """Stop taking jobs; wait up to ``grace`` s for those planning here."""
        self.queue.stop(grace)
        self.deliverer.close()
        self.store.close()

    # ---------------------------------------------------------------- API

    def submit(self, request: PlanJobRequest, job_id: str | None = None) -> dict:
        """Store a new job and queue it; raises TooLarge / InvalidRequest before queueing."""
        check_limits(self.settings, request)
        check_estimate(self.settings, request)
        callback = None
        if request.callback is not None:
            secret = request.callback.secret or self.settings.webhook_secret
            if secret is None:
                raise InvalidRequest("missing_secret", "a callback needs a secret, or the service's "
                                     "NAHACO_WEBHOOK_SECRET", "callback.secret")
            if not valid_secret(secret):
                raise InvalidRequest("bad_secret", "a Standard Webhooks secret is whsec_ and the base64 of 16 "
                                     "to 64 bytes", "callback.secret")
            callback = {"url": request.callback.url, "secret": request.callback.secret}
        job = {
            "id": job_id or uuid.uuid4().hex, "status": "queued", "created": time.time(),
            "request": request.model_dump(mode="json", exclude={"callback"}), "callback": callback,
        }
        self.store.create(job)
        self.store.add_event(job["id"], "status", {"status": "queued"})
        self.queue.enqueue(job["id"])
        return self.store.get(job["id"])

    def get(self, job_id: str) -> dict:
        job = self.store.get(job_id)
        if job is None:
            raise NotFound("not_found", f"no plan job {job_id!r}")
        return job

    def cancel(self, job_id: str, wait: float = 1.5) -> dict:
        """Stop a job: a queued one never starts; a running one stops searching and keeps
        its best plan. Waits up to ``wait`` s for it to finish; idempotent."""
        job = self.get(job_id)
        if job["status"] in FINISHED:
            return job
        self.store.update(job_id, cancel_requested=True)
        with self._lock:
            event = self._cancels.get(job_id)
        if event is not None:
            event.set()
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            job = self.get(job_id)
            if job["status"] in FINISHED:
                return job
            if job["status"] == "queued" and self._finish_queued_cancel(job_id):
                return self.get(job_id)
            time.sleep(0.05)
        return self.get(job_id)

    def _finish_queued_cancel(self, job_id: str) -> bool:
        """A cancelled job still in the queue ends here (whoever claims it later skips it)."""
        job = self.store.get(job_id)
        if job is None or job["status"] != "queued":
            return False
        self.store.update(job_id, status="cancelled", finished=time.time())
        self._ended(job_id)
        return True

    # ---------------------------------------------------------------- running

    def run(self, job_id: str, claimed: bool = False) -> None:
        """Plan one job to its end (blocking; on a queue worker's thread)."""
        job = self.store.get(job_id)
        if job is None or job["status"] in FINISHED:
            return
        if job["cancel_requested"]:
            self._finish_queued_cancel(job_id)
            return
        if not claimed:
            if job["status"] == "running" and job["attempts"] >= self.settings.job_attempts:
                # Taken over from workers that died with it, too often: say so, do not loop.
                self.store.update(job_id, status="failed", finished=time.time(), error={
                    "code": "interrupted", "message": f"its worker died while planning, {job['attempts']} times",
                    "field": None})
                self._ended(job_id)
                return
            self.store.update(job_id, status="running", started=time.time(), worker=self.worker,
                              attempts=job["attempts"] + 1)
        self.store.add_event(job_id, "status", {"status": "running", "worker": self.worker})
        request = PlanRequest.model_validate(job["request"])
        cancel = threading.Event()
        with self._lock:
            self._cancels[job_id] = cancel
        watcher = threading.Thread(target=self._watch_cancel, args=(job_id, cancel), daemon=True,
                                   name=f"cancel-{job_id[:8]}")
        watcher.start()
        ticket = None
        try:
            ticket = self._planning_place(request, cancel)
            if ticket is None:  # cancelled, or shutting down, before a place was free
                self._end_unstarted(job_id, cancel)
                return
            future = self.service.pool.submit(
                self._plan, request, job_id, ticket, cancel)
            response = future.result()
            status = "cancelled" if cancel.is_set() else "succeeded"
            self.store.update(job_id, status=status, finished=time.time(), result=response.model_dump(mode="json"),
                              progress={"elapsed_ms": response.solver.elapsed_ms,
                                        "iterations": response.solver.iterations, "best_cost": response.totals.cost})
        except ServiceError as exc:
            self.store.update(job_id, status="failed", finished=time.time(), error=exc.body()["error"])
        except Exception:
            log.exception("plan job %s failed", job_id)
            self.store.update(job_id, status="failed", finished=time.time(), error={
                "code": "internal_error", "message": "the service failed to plan this job", "field": None})
        finally:
            if ticket is not None:
                self.service.admission.release(ticket)
            with self._lock:
                self._cancels.pop(job_id, None)
            cancel.set()  # ends the watcher
        self._ended(job_id)

    def _planning_place(self, request: PlanRequest, cancel: threading.Event):
        """Wait for a free planning place (never queue behind plans: a job waits here)."""
        admission = self.service.admission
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

    def _plan(self, request: PlanRequest, job_id: str, ticket, cancel: threading.Event):
        self.service.admission.start(ticket)
        last = [0.0]

        def published(progress: Progress) -> None:
            now = time.monotonic()
            if now - last[0] < self.settings.job_progress_s:
                return
            last[0] = now
            figures = {"elapsed_ms": round(progress.elapsed_ms, 3), "iterations": progress.iterations,
                       "best_cost": progress.best_cost}
            self.store.update(job_id, progress=figures, result=progress.best().model_dump(mode="json"))
            self.store.add_event(job_id, "progress", figures)

        start = time.perf_counter()
        deadline = start + (time_limit_ms(self.settings, request) or self.settings.max_time_limit_ms) / 1000.0
        with self.service.watchdog.watch(deadline, job_id):
            return self.service.planner.plan(request, start=start, plan_id=job_id, cancel=cancel,
                                             on_progress=published)

    def _watch_cancel(self, job_id: str, cancel: threading.Event) -> None:
        """Pick up a cancel request set by any replica (the store is the only channel)."""
        while not cancel.wait(0.25):
            job = self.store.get(job_id)
            if job is None or job["cancel_requested"]:
                cancel.set()

    def _end_unstarted(self, job_id: str, cancel: threading.Event) -> None:
        job = self.store.get(job_id)
        if job is not None and job["cancel_requested"]:
            self.store.update(job_id, status="cancelled", finished=time.time())
            self._ended(job_id)
        else:  # shutting down: back to the queue, for this replica's successor or another
            self.store.update(job_id, status="queued")

    def _ended(self, job_id: str) -> None:
        job = self.store.get(job_id)
        self.store.add_event(job_id, "status", {"status": job["status"]})
        self.service.metrics.jobs.labels(job["status"]).inc()
        if job["callback"] is not None:
            secret = job["callback"]["secret"] or self.settings.webhook_secret
            self.deliverer.send(job["callback"]["url"], secret, f"plan_job.{job['status']}",
                                view(job).model_dump(mode="json"),
                                lambda state: self.store.update(job_id, webhook=state))


class LocalQueue:
    """One replica's queue over a SQLite store: claims queued jobs while a planning
    thread is free and runs each on a thread of its own."""

    def __init__(self, jobs: Jobs):
        self.jobs = jobs
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._running: list[threading.Thread] = []
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        again, failed = self.jobs.store.requeue_running(self.jobs.settings.job_attempts)
        if again or failed:
            log.warning("after a restart: %d interrupted jobs queued again, %d failed as interrupted",
                        len(again), len(failed))
        for job_id in failed:
            self.jobs._ended(job_id)
        self._thread = threading.Thread(target=self._loop, name="job-queue", daemon=True)
        self._thread.start()

    def enqueue(self, job_id: str) -> None:
        self._wake.set()

    def _loop(self) -> None:
        admission = self.jobs.service.admission
        while not self._stop.is_set():
            self._running = [t for t in self._running if t.is_alive()]
            if len(self._running) < admission.workers and admission.is_open:
                job = self.jobs.store.claim(self.jobs.worker)
                if job is not None:
                    t = threading.Thread(target=self.jobs.run, args=(job["id"], True), name=f"job-{job['id'][:8]}")
                    t.start()
                    self._running.append(t)
                    continue
            self._wake.wait(0.2)
            self._wake.clear()

    def stop(self, grace: float) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        end = time.monotonic() + grace
        for t in self._running:
            t.join(timeout=max(0.0, end - time.monotonic()))
